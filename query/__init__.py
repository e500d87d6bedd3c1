"""The query layer: stores behind :class:`GraphStore`, opened by :func:`open_store`."""

from bimloc.query.open import open_store, opened
from bimloc.query.store import EmbeddedStore, GraphStore

__all__ = ["EmbeddedStore", "GraphStore", "open_store", "opened"]
