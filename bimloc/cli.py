"""The one ``bimloc`` command. Each layer contributes its subcommands from its own ``cli`` module;
this file only assembles them and turns :class:`BimlocError` into a one-line message."""

from __future__ import annotations

import importlib
import sys

import typer

from bimloc.core.errors import BimlocError

app = typer.Typer(
    name="bimloc",
    help="BIM knowledge graph for robot localization: ingest IFC, query, localize, compare.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

# Layers that register commands; each module exposes ``register(app: typer.Typer) -> None``.
_LAYERS = (
    "bimloc.ingest.cli",
    "bimloc.query.export",
    "bimloc.query.cli",
    "bimloc.sim.cli",
    "bimloc.localizer.cli",
    "bimloc.localizer.ros.cli",
    "bimloc.mapping.cli",
    "bimloc.demo",
)

for _name in _LAYERS:
    importlib.import_module(_name).register(app)


def main() -> None:
    try:
        app()
    except BimlocError as exc:
        typer.echo(f"bimloc: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        typer.echo("bimloc: interrupted", err=True)
        sys.exit(130)
