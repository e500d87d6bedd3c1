"""``bimloc query | update | load | near | features | serve``: a thin CLI over the query layer.

Values given on the command line (storey names, classes, IRIs, ``--bind``) reach SPARQL as RDF
terms; only the SPARQL text a user writes themselves (``-e``, a .rq file, ``--where``) is
query text.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Annotated

import pyoxigraph as ox
import typer

from bimloc.core.errors import BimlocError
from bimloc.query.open import open_store, opened
from bimloc.query.store import Term

STORE_HELP = "store directory, or http(s):// URL of a SPARQL endpoint (e.g. a Fuseki dataset)"
RDF_EXTENSIONS = {
    ".ttl": ox.RdfFormat.TURTLE,
    ".nt": ox.RdfFormat.N_TRIPLES,
    ".nq": ox.RdfFormat.N_QUADS,
    ".rdf": ox.RdfFormat.RDF_XML,
    ".owl": ox.RdfFormat.RDF_XML,
    ".xml": ox.RdfFormat.RDF_XML,
    ".jsonld": ox.RdfFormat.JSON_LD,
    ".json": ox.RdfFormat.JSON_LD,
    ".trig": ox.RdfFormat.TRIG,
}
RDF_FORMAT_NAMES = {
    "ttl": ox.RdfFormat.TURTLE,
    "nt": ox.RdfFormat.N_TRIPLES,
    "nq": ox.RdfFormat.N_QUADS,
    "xml": ox.RdfFormat.RDF_XML,
    "jsonld": ox.RdfFormat.JSON_LD,
    "trig": ox.RdfFormat.TRIG,
}


def read_sparql(expr: str | None, file: Path | None, kind: str) -> str:
    if (expr is None) == (file is None):
        raise BimlocError(f"give the {kind} either with -e TEXT or as a file")
    if file is None:
        assert expr is not None
        return expr
    try:
        return file.read_text(encoding="utf-8")
    except OSError as exc:
        raise BimlocError(f"cannot read {kind}: {exc.strerror}", file) from None


def parse_binding(spec: str) -> tuple[str, Term]:
    """``NAME=VALUE``: VALUE in Turtle term syntax (``<iri>``, ``"text"@en``, ``12``, ``true``)
    is that term, anything else a plain string. Parsed by pyoxigraph as exactly one term."""
    name, sep, value = spec.partition("=")
    if not sep or not name.strip("?$").isidentifier():
        raise BimlocError(f"--bind wants NAME=VALUE, got {spec!r}")
    try:
        triples = list(ox.parse(f"<urn:x:s> <urn:x:p> {value} .", ox.RdfFormat.TURTLE))
    except SyntaxError:
        triples = []
    if len(triples) == 1 and not isinstance(triples[0].object, ox.BlankNode):
        return name.strip("?$"), triples[0].object
    return name.strip("?$"), ox.Literal(value)


def _echo(data: bytes) -> None:
    sys.stdout.buffer.write(data)
    if not data.endswith(b"\n"):
        sys.stdout.buffer.write(b"\n")
    sys.stdout.flush()


FEATURES = typer.Typer(help="Switch map features off and on for a sensor (recorded with PROV).")


def query_cmd(
    store: Annotated[str, typer.Option("--store", help=STORE_HELP)],
    file: Annotated[Path | None, typer.Argument(help="a .rq file with the query")] = None,
    expr: Annotated[str | None, typer.Option("-e", "--expr", help="the query text")] = None,
    fmt: Annotated[
        str,
        typer.Option(
            "--format",
            "-f",
            help="table | json | xml | csv | tsv (SELECT/ASK); table | ttl | nt | xml | json (graphs)",
        ),
    ] = "table",
    bind: Annotated[
        list[str] | None, typer.Option("--bind", help="NAME=VALUE bound as an RDF term (repeatable)")
    ] = None,
) -> None:
    """Run a SPARQL query (SELECT, ASK, CONSTRUCT, DESCRIBE)."""
    from bimloc.query import results
    from bimloc.query.sparqltext import query_form

    sparql = read_sparql(expr, file, "query")
    bindings = dict(parse_binding(b) for b in bind or [])
    graph = query_form(sparql) in ("CONSTRUCT", "DESCRIBE")
    with opened(store, read_only=True) as s:
        ser = results.evaluate(s, sparql, ("nt" if graph else "tsv") if fmt == "table" else fmt, bindings)
    if fmt == "table":
        from rich.console import Console

        Console().print(results.table(ser))
        return
    _echo(ser.data)


def update_cmd(
    store: Annotated[str, typer.Option("--store", help=STORE_HELP)],
    file: Annotated[Path | None, typer.Argument(help="a .ru file with the update")] = None,
    expr: Annotated[str | None, typer.Option("-e", "--expr", help="the update text")] = None,
    bind: Annotated[
        list[str] | None, typer.Option("--bind", help="NAME=VALUE bound as an RDF term (repeatable)")
    ] = None,
) -> None:
    """Run a SPARQL Update (one transaction)."""
    sparql = read_sparql(expr, file, "update")
    with opened(store) as s:
        s.update(sparql, dict(parse_binding(b) for b in bind or []))
    typer.echo("update applied", err=True)


def load_cmd(
    file: Annotated[Path, typer.Argument(help="RDF file: .ttl .nt .nq .rdf/.owl .jsonld .trig")],
    store: Annotated[str, typer.Option("--store", help=STORE_HELP)],
    graph: Annotated[str | None, typer.Option("--graph", help="named graph IRI for a triples file")] = None,
    fmt: Annotated[str | None, typer.Option("--format", help="ttl | nt | nq | xml | jsonld | trig")] = None,
) -> None:
    """Load an RDF file into the store in one transaction (all of it or nothing)."""
    rdf_format = RDF_FORMAT_NAMES.get(fmt) if fmt else RDF_EXTENSIONS.get(file.suffix.lower())
    if rdf_format is None:
        raise BimlocError(
            f"unknown RDF format {fmt or file.suffix!r} (use --format {'|'.join(RDF_FORMAT_NAMES)})", file
        )
    if graph is not None:
        if rdf_format in (ox.RdfFormat.N_QUADS, ox.RdfFormat.TRIG):
            raise BimlocError(f"{rdf_format.name} names its own graphs; --graph is for triple files", file)
        try:
            ox.NamedNode(graph)
        except ValueError as exc:
            raise BimlocError(f"--graph is not an IRI: {exc}") from None
    try:
        data = file.read_bytes()
    except OSError as exc:
        raise BimlocError(f"cannot read: {exc.strerror}", file) from None
    with opened(store) as s:
        try:
            s.load(data, rdf_format, graph)
        except BimlocError as exc:
            raise BimlocError(str(exc), file) from None
    typer.echo(f"loaded {file} ({rdf_format.name}) into {graph or 'the default graph'}", err=True)


def near_cmd(
    store: Annotated[str, typer.Option("--store", help=STORE_HELP)],
    storey: Annotated[str, typer.Option("--storey", help="storey name (rdfs:label) or IRI")],
    pose: Annotated[
        tuple[float, float, float], typer.Option("--pose", help="X Y YAW in the storey frame (m, rad)")
    ],
    radius: Annotated[float, typer.Option("--radius", help="metres")] = 6.0,
    sensor: Annotated[str, typer.Option("--sensor")] = "lidar2d",
    fmt: Annotated[str, typer.Option("--format", "-f", help="table | json")] = "table",
) -> None:
    """The robot's query: features perceivable by SENSOR within RADIUS of the pose."""
    from bimloc.query import map as query_map
    from bimloc.query.results import feature_rows

    x, y, _yaw = pose
    with opened(store, read_only=True) as s:
        rows = feature_rows(query_map.near(s, storey, x, y, radius, sensor), x, y)
    if fmt == "json":
        _echo(json.dumps(rows, indent=1).encode())
        return
    if fmt != "table":
        raise BimlocError(f"--format {fmt!r}: use table or json")
    from rich.console import Console
    from rich.table import Table

    t = Table("feature", "kind", "ifcClass", "globalId", "distance", "wkt", caption=f"{len(rows)} feature(s)")
    for r in rows:
        t.add_row(r["feature"], r["kind"], r["ifcClass"], r["globalId"], f"{r['distance']:.3f}", r["wkt"])
    Console().print(t)


def _selection(iris: list[str], ifc_class: str | None, where: str | None):
    from bimloc.query.toggle import parse_selection

    return parse_selection(iris, ifc_class, where)


def _switch(action: str, store: str, iris: list[str], ifc_class, where, sensor: str, agent) -> None:
    from bimloc.query.toggle import switch

    with opened(store) as s:
        t = switch(s, action, _selection(iris, ifc_class, where), sensor=sensor, agent=agent)
    if not t.features:
        typer.echo(f"nothing to {action}: no selected feature is in that state", err=True)
        return
    typer.echo(
        f"{action}d {len(t.features)} feature(s) for {t.sensor}; undo with: bimloc features undo --store {store} {t.activity}"
    )


def switch_command(action: str, doc: str):
    """``features disable`` and ``features enable`` take the same selection; only the verb differs."""

    def command(
        store: Annotated[str, typer.Option("--store", help=STORE_HELP)],
        iris: Annotated[list[str] | None, typer.Argument(help="feature IRIs")] = None,
        sensor: Annotated[str, typer.Option("--sensor")] = "lidar2d",
        ifc_class: Annotated[
            str | None, typer.Option("--class", help="IFC class of the represented element")
        ] = None,
        where: Annotated[
            str | None, typer.Option("--where", help="SPARQL group pattern over ?feature")
        ] = None,
        agent: Annotated[
            str | None, typer.Option("--agent", help="who switches (default $BIMLOC_AGENT or login)")
        ] = None,
    ) -> None:
        _switch(action, store, iris or [], ifc_class, where, sensor, agent)

    command.__doc__ = doc
    FEATURES.command(action)(command)


switch_command(
    "disable", "Stop SENSOR from using the selected features (perceivable_by off, disabled_for on)."
)
switch_command("enable", "Give disabled features back to SENSOR.")


@FEATURES.command("undo")
def undo_cmd(
    store: Annotated[str, typer.Option("--store", help=STORE_HELP)],
    activity: Annotated[str | None, typer.Argument(help="the switch to undo (default: the latest)")] = None,
    agent: Annotated[str | None, typer.Option("--agent")] = None,
) -> None:
    """Reverse a recorded switch, exactly on the features it changed."""
    from bimloc.query.toggle import undo

    with opened(store) as s:
        t = undo(s, activity, agent=agent)
    typer.echo(f"{t.action}d {len(t.features)} feature(s) again ({t.activity})")


@FEATURES.command("list")
def list_cmd(
    store: Annotated[str, typer.Option("--store", help=STORE_HELP)],
    iris: Annotated[list[str] | None, typer.Argument(help="feature IRIs")] = None,
    sensor: Annotated[str, typer.Option("--sensor")] = "lidar2d",
    ifc_class: Annotated[str | None, typer.Option("--class")] = None,
    where: Annotated[str | None, typer.Option("--where", help="SPARQL group pattern over ?feature")] = None,
    history: Annotated[bool, typer.Option("--history", help="list the recorded switches instead")] = False,
    fmt: Annotated[str, typer.Option("--format", "-f", help="table | json")] = "table",
) -> None:
    """Features and their state for SENSOR (on / disabled / not perceivable), or the switches."""
    from bimloc.query import toggle
    from bimloc.query.results import compact

    with opened(store, read_only=True) as s:
        if history:
            rows = toggle.history(s)
            cols = ["act", "action", "sensor", "agentName", "time", "n", "undoes", "undoneBy"]
        else:
            rows = toggle.list_features(s, sensor, _selection(iris or [], ifc_class, where))
            cols = ["feature", "kind", "ifcClass", "globalId", "state"]
    if fmt == "json":
        _echo(json.dumps([{c: r[c].value for c in cols if c in r} for r in rows], indent=1).encode())
        return
    from rich.console import Console
    from rich.table import Table

    t = Table(*cols, caption=f"{len(rows)} row(s)")
    for r in rows:
        t.add_row(*(compact(r.get(c)) for c in cols))
    Console().print(t)


def serve_cmd(
    store: Annotated[str, typer.Option("--store", help="store directory this process will own")],
    host: Annotated[
        str | None, typer.Option("--host", help="bind address (default 127.0.0.1, loopback only)")
    ] = None,
    port: Annotated[int | None, typer.Option("--port", min=0, max=65535, help="port (default 7878)")] = None,
    update_token: Annotated[
        str | None,
        typer.Option(
            "--update-token",
            help="enables updates for `Authorization: Bearer TOKEN` (or $BIMLOC_UPDATE_TOKEN)",
        ),
    ] = None,
    timeout: Annotated[
        float | None, typer.Option("--timeout", help="query time limit in seconds (default 10)")
    ] = None,
    max_results: Annotated[
        int | None, typer.Option("--max-results", help="result rows or triples limit (default 100000)")
    ] = None,
    cors: Annotated[
        list[str] | None,
        typer.Option("--cors", help="allowed browser origin (repeatable); none by default"),
    ] = None,
    allow_load: Annotated[
        bool, typer.Option("--allow-load", help="allow SPARQL LOAD (reads URLs/files)")
    ] = False,
    allow_service: Annotated[
        bool, typer.Option("--allow-service", help="allow SERVICE (fetches URLs)")
    ] = False,
    allowed_host: Annotated[
        list[str] | None,
        typer.Option(
            "--allowed-host", help="Host header name to accept (repeatable); default: the bind address"
        ),
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="TOML file with a serve table (ServerConfig fields)")
    ] = None,
) -> None:
    """Serve the store over the SPARQL 1.1 Protocol (read-only unless an update token is set)."""
    from bimloc.query.server import ServerConfig, serve

    base = ServerConfig.from_toml(config)
    given = {
        "host": host,
        "port": port,
        "update_token": update_token or os.environ.get("BIMLOC_UPDATE_TOKEN"),
        "timeout_s": timeout,
        "max_results": max_results,
        "cors_origins": tuple(cors or ()) or None,
        "allowed_hosts": tuple(allowed_host or ()) or None,
        "allow_load": allow_load or None,
        "allow_service": allow_service or None,
    }
    cfg = dataclasses.replace(base, **{k: v for k, v in given.items() if v is not None})
    if not 0 <= cfg.port <= 65535:  # a [serve] table's port is not checked by typer
        raise BimlocError(f"serve.port must be 0..65535, got {cfg.port}", config)
    serve(open_store(store), cfg)


def register(app: typer.Typer) -> None:
    app.command("query")(query_cmd)
    app.command("update")(update_cmd)
    app.command("load")(load_cmd)
    app.command("near")(near_cmd)
    app.add_typer(FEATURES, name="features")
    app.command("serve")(serve_cmd)
