"""``bimloc ingest``, ``bimloc ifcowl`` and ``bimloc models``: thin commands over the library.

``run_ingest`` does all the work in memory first (open, ifcOWL, robot map) and touches the
store only at the end, in :func:`bimloc.ingest.catalog.commit_model`, so a bad file or an error
mid-way leaves the store exactly as it was.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import typer

from bimloc import ontology as O


@dataclass
class IngestResult:
    model_id: str
    schema: str
    triples: dict[str, int]  # graph IRI -> triples
    summary: dict = field(default_factory=dict)  # from the robot map builder
    seconds: float = 0.0
    path: str = ""  # "bulk" or "diff" (see commit_model)
    timings: dict[str, float] = field(default_factory=dict)  # stage -> seconds


def _robot_map(model, model_id: str):
    """B's map builder if it is installed, else None (ingest then writes ifcOWL only)."""
    try:
        from bimloc.ingest.robotmap import build_map  # type: ignore[attr-defined]
    except ImportError:
        return None
    return build_map(model, model_id)


def run_ingest(
    source: Path,
    store_dir: str | Path,
    model_id: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> IngestResult:
    from bimloc.ingest.catalog import commit_model, entry
    from bimloc.ingest.ifcowl import convert
    from bimloc.ingest.reader import open_ifc
    from bimloc.query.store import open_store

    t0 = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(stage: str, start: float) -> float:
        now = time.perf_counter()
        timings[stage] = now - start
        return now

    model = open_ifc(source)
    t = lap("open", t0)
    mid = O.slug(model_id or source.stem)
    ifcowl = convert(model, O.model_base(mid), source=source, progress=progress)
    t = lap("ifcowl", t)
    graphs = {O.ifcowl_graph(mid): ifcowl}
    result = _robot_map(model, mid)
    t = lap("robot_map", t)
    summary: dict = {"robot_map": "not built (bimloc.ingest.robotmap.build_map not available)"}
    if result is not None:
        graphs[O.map_graph(mid)] = result.ntriples
        summary = dict(result.summary)
    counts = {g: data.count(b"\n") for g, data in graphs.items()}
    schema = model.schema_identifier if hasattr(model, "schema_identifier") else model.schema
    store = open_store(store_dir)
    try:
        how = commit_model(store, mid, graphs, entry(mid, source, schema, counts))
    finally:
        store.close()
    lap("store", t)
    return IngestResult(mid, schema, counts, summary, time.perf_counter() - t0, how, timings)


@contextmanager
def _progress(total: int, label: str):
    """A rich progress bar that only appears when the job runs longer than a second."""
    from rich.progress import Progress

    start = time.perf_counter()
    bar: list = []

    def update(n: int) -> None:
        if not bar and time.perf_counter() - start > 1.0:
            p = Progress(transient=True)
            p.start()
            bar.extend([p, p.add_task(label, total=total)])
        if bar:
            bar[0].update(bar[1], completed=n)

    try:
        yield update
    finally:
        if bar:
            bar[0].stop()


def _entity_count(path: Path) -> int:
    """A cheap estimate of the entity count for the progress bar (lines starting with '#')."""
    with path.open("rb") as fh:
        return sum(1 for line in fh if line.startswith(b"#"))


def _brief(v: object) -> str:
    """One short cell for a summary value (dicts as k=v, lists by their length)."""
    if isinstance(v, dict):
        return ", ".join(f"{k}={x}" for k, x in v.items())
    if isinstance(v, list | tuple):
        return f"{len(v)} items"
    return str(v)


def register(app: typer.Typer) -> None:
    @app.command("ingest")
    def ingest_cmd(
        model: Annotated[Path, typer.Argument(help="IFC file (IFC2X3, IFC4, IFC4X3_ADD2)")],
        store: Annotated[Path, typer.Option("--store", help="on-disk store directory")],
        model_id: Annotated[str | None, typer.Option("--model-id", help="defaults to the file name")] = None,
    ) -> None:
        """Ingest an IFC model: ifcOWL graph + robot map graph + catalog entry, atomically."""
        from rich.console import Console
        from rich.table import Table

        from bimloc.ingest.reader import open_ifc

        open_ifc  # noqa: B018  (imported early so a missing ifcopenshell fails before any work)
        total = _entity_count(model) if model.is_file() else 0
        with _progress(total, f"ifcOWL {model.name}") as bar:
            res = run_ingest(model, store, model_id, progress=bar)
        t = Table(title=f"ingested {res.model_id} ({res.schema}) in {res.seconds:.2f} s", show_header=False)
        for g, n in res.triples.items():
            t.add_row(g.rsplit("/", 1)[-1] + " graph", f"{n:,} triples")
        for k, v in res.summary.items():
            t.add_row(str(k), _brief(v))
        t.add_row("stage seconds", ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items()))
        Console().print(t)

    @app.command("ifcowl")
    def ifcowl_cmd(
        model: Annotated[Path, typer.Argument(help="IFC file")],
        out: Annotated[Path, typer.Option("-o", "--out", help="N-Triples output file")],
        base: Annotated[str | None, typer.Option("--base", help="instance base IRI")] = None,
    ) -> None:
        """Convert IFC to ifcOWL N-Triples (the job IFCtoRDF does)."""
        from bimloc.ingest.ifcowl import convert_to_file
        from bimloc.ingest.reader import open_ifc

        t0 = time.perf_counter()
        f = open_ifc(model)
        n = convert_to_file(f, base or O.model_base(model.stem), out, source=model)
        typer.echo(f"{out}: {n:,} bytes in {time.perf_counter() - t0:.2f} s")

    @app.command("models")
    def models_cmd(store: Annotated[Path, typer.Option("--store", help="on-disk store directory")]) -> None:
        """List the models ingested in a store (complete ones only)."""
        from rich.console import Console
        from rich.table import Table

        from bimloc.ingest.catalog import list_models
        from bimloc.query.store import open_store

        st = open_store(store)
        try:
            records = list_models(st)
        finally:
            st.close()
        if not records:
            typer.echo(f"no models in {store}")
            return
        rows = [(r.label, r.schema, str(r.triples), r.generated, r.source) for r in records]
        if not sys.stdout.isatty():  # plain tab-separated lines for scripts and pipes
            typer.echo("\n".join("\t".join(row) for row in rows))
            return
        t = Table("model", "schema", "triples", "ingested", "source")
        for row in rows:
            t.add_row(*row)
        Console().print(t)
