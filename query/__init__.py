"""The graph layer: stores (embedded pyoxigraph by default, a remote SPARQL endpoint for larger
deployments), GeoSPARQL functions, the spatial index and the robot's feature query."""

from bimloc.query.store import EmbeddedStore, GraphStore, open_store

__all__ = ["EmbeddedStore", "GraphStore", "open_store"]
