"""``bimloc ingest``, ``bimloc ifcowl`` and ``bimloc models``: thin commands over the library
(:mod:`bimloc.ingest.pipeline`)."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from bimloc import ontology


@contextmanager
def _progress():
    """Rich progress bars (one per stage) that appear only once the job has run a second."""
    from rich.progress import Progress as Bars

    start = time.perf_counter()
    bars: list = []
    tasks: dict[str, object] = {}

    def update(stage: str, done: int, total: int) -> None:
        if not bars:
            if time.perf_counter() - start < 1.0:
                return
            bars.append(Bars(transient=True))
            bars[0].start()
        if stage not in tasks:
            tasks[stage] = bars[0].add_task(stage, total=total)
        bars[0].update(tasks[stage], completed=done, total=total)

    try:
        yield update
    finally:
        if bars:
            bars[0].stop()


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

        from bimloc.ingest.pipeline import run_ingest

        with _progress() as bar:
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
        n = convert_to_file(f, base or ontology.model_base(model.stem), out, source=model)
        typer.echo(f"{out}: {n:,} bytes in {time.perf_counter() - t0:.2f} s")

    @app.command("models")
    def models_cmd(store: Annotated[Path, typer.Option("--store", help="on-disk store directory")]) -> None:
        """List the models ingested in a store (complete ones only)."""
        from rich.console import Console
        from rich.table import Table

        from bimloc.ingest.catalog import list_models
        from bimloc.query.open import opened

        with opened(store, read_only=True) as st:
            records = list_models(st)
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
