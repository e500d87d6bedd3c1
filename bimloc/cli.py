"""The one ``bimloc`` command. Each layer contributes its subcommands from its own ``cli`` module;
this file only assembles them and turns :class:`BimlocError`, and the file system's refusals
(:class:`OSError`: an output path that cannot be written, a full disk), into a one-line message."""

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


def versions() -> list[str]:
    """What ``bimloc --version`` prints: the package, the ontology (``owl:versionInfo`` of
    ``bimloc.ttl``), and the schemas bimloc reads and writes with the libraries behind them.
    Read from metadata and files only, so it stays as fast as ``--help``."""
    import re
    from importlib.metadata import PackageNotFoundError, version

    from bimloc import ontology

    def ver(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "not installed"

    ttl = ontology.data_file("bimloc.ttl").read_text()
    found = re.search(r'owl:versionInfo\s+"([^"]+)"', ttl)
    return [
        f"bimloc {ver('bimloc')}",
        f"ontology {ontology.BASE.rstrip('/')} {found.group(1) if found else 'unversioned'} "
        "(bimloc.ttl, shapes.ttl, rules.ttl)",
        f"IFC schemas {', '.join(ontology.IFCOWL_NS)} as ifcOWL (ifcopenshell {ver('ifcopenshell')})",
        f"BCF 3.0, 2.1 (bcf-client {ver('bcf-client')}); GeoJSON RFC 7946 (pyproj {ver('pyproj')})",
        f"SPARQL 1.1, GeoSPARQL 1.1 (pyoxigraph {ver('pyoxigraph')})",
    ]


def _version(value: bool) -> None:
    if value:
        typer.echo("\n".join(versions()))
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", is_eager=True, callback=_version, help="package, schema and ontology versions"
    ),
    quiet: bool = typer.Option(
        False, "--quiet", "-q", help="no progress bars (off anyway when stderr is not a terminal)"
    ),
) -> None:
    """BIM knowledge graph for robot localization: ingest IFC, query, localize, compare."""
    from bimloc.core.progress import set_quiet

    set_quiet(quiet)


def main() -> None:
    try:
        app()
    except BimlocError as exc:
        typer.echo(f"bimloc: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except OSError as exc:  # the machine's answer about a path the user named, not a bug
        where = f"{exc.filename}: " if exc.filename is not None else ""
        typer.echo(f"bimloc: error: {where}{exc.strerror or exc}", err=True)
        sys.exit(BimlocError.exit_code)
    except KeyboardInterrupt:
        typer.echo("bimloc: interrupted", err=True)
        sys.exit(130)
