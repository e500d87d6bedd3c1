"""``bimloc ingest``, ``bimloc ifcowl`` and ``bimloc models``: thin commands over the library
(:mod:`bimloc.ingest.pipeline`)."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from bimloc import ontology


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
        store: Annotated[
            str, typer.Option("--store", help="store directory, or http(s):// URL of a running endpoint")
        ],
        model_id: Annotated[str | None, typer.Option("--model-id", help="defaults to the file name")] = None,
    ) -> None:
        """Ingest an IFC model: ifcOWL graph + robot map graph + catalog entry, atomically."""
        from rich.console import Console
        from rich.table import Table

        from bimloc.core.progress import bars
        from bimloc.ingest.pipeline import run_ingest

        with bars() as bar:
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
        from bimloc.core.progress import bars
        from bimloc.ingest.ifcowl import convert_to_file
        from bimloc.ingest.reader import open_ifc

        t0 = time.perf_counter()
        f = open_ifc(model)
        with bars() as bar:
            n = convert_to_file(
                f, base or ontology.model_base(model.stem), out, source=model,
                progress=lambda done, total: bar("ifcOWL", done, total),
            )  # fmt: skip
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
