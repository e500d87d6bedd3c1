"""GeoSPARQL for the embedded store: ``geof:`` functions, geometry literals, topology
properties and the index-backed rewrite. :func:`install` is the one entry point the endpoint
and the CLI call."""

from __future__ import annotations

from bimloc.query.geosparql.functions import functions, holds
from bimloc.query.geosparql.wkt import Geo, parse_term, parse_wkt, to_term


def install(store: object, rewrite: bool = True) -> None:
    """Register every ``geof:`` function on an :class:`EmbeddedStore` and, with ``rewrite``,
    route its queries through the index rewrite (spatial FILTERs, topology properties).
    Idempotent. A remote store has its own GeoSPARQL engine, so it is left alone."""
    table = getattr(store, "custom_functions", None)
    if not isinstance(table, dict):
        return
    table.update(functions())
    if not rewrite or getattr(store, "_geosparql_rewrite", False):
        return
    # The store's query entry point (``query_raw`` when present: ``query`` and the endpoint's
    # streaming results both go through it) sees the rewritten text; bindings pass unchanged.
    name = "query_raw" if hasattr(store, "query_raw") else "query"
    inner = getattr(store, name)

    def rewritten(sparql: str, bindings=None):  # type: ignore[no-untyped-def]
        from bimloc.query.geosparql.properties import rewrite_properties
        from bimloc.query.rewrite import rewrite as rewrite_filters

        text = rewrite_properties(store, sparql)  # type: ignore[arg-type]
        return inner(rewrite_filters(store, text, bindings), bindings)  # type: ignore[arg-type]

    setattr(store, name, rewritten)
    store._geosparql_rewrite = True  # type: ignore[attr-defined]


__all__ = ["Geo", "functions", "holds", "install", "parse_term", "parse_wkt", "to_term"]
