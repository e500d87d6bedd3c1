"""GeoSPARQL for the embedded store: ``geof:`` functions, geometry literals, topology
properties and the index-backed rewrite. :func:`install` is the one entry point the endpoint
and the CLI call."""

from __future__ import annotations

from bimloc.query.geosparql.functions import functions, holds
from bimloc.query.geosparql.wkt import Geo, parse_term, parse_wkt, to_term


def install(store: object) -> None:
    """Register every ``geof:`` function on an :class:`EmbeddedStore` (idempotent). A remote
    store has its own GeoSPARQL engine, so it is left alone."""
    table = getattr(store, "custom_functions", None)
    if isinstance(table, dict):
        table.update(functions())


__all__ = ["Geo", "functions", "holds", "install", "parse_term", "parse_wkt", "to_term"]
