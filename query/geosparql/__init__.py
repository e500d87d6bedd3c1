"""GeoSPARQL for the embedded store: ``geof:`` functions, geometry literals, topology
properties and the index-backed rewrite, put together by :class:`GeoSparqlStore`."""

from __future__ import annotations

from bimloc.query.geosparql.functions import functions, holds
from bimloc.query.geosparql.store import GeoSparqlStore
from bimloc.query.geosparql.wkt import Geo, parse_term, parse_wkt, to_term

__all__ = ["Geo", "GeoSparqlStore", "functions", "holds", "parse_term", "parse_wkt", "to_term"]
