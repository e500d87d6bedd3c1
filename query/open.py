"""The one way a store is opened, for every command and library entry point.

- ``http(s)://...`` is a remote SPARQL 1.1 endpoint (:class:`RemoteStore`; it has its own
  GeoSPARQL engine), reached as the ``[remote]`` table of ``bimloc.toml`` says (explicit
  query/update/Graph Store URLs, Bearer or Basic authentication);
- anything else is an on-disk store directory, opened read-write (which also recovers from a
  crashed commit) and wrapped in :class:`GeoSparqlStore`. A reader (``read_only``) needs the
  directory to exist, and when another process owns the store (``bimloc serve``) it falls back
  to a read-only snapshot and says so. A read-only open is not the default: it can fail on
  files the owner has just compacted away.
"""

from __future__ import annotations

import gc
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from bimloc.core.errors import BimlocError, StoreBusyError
from bimloc.query.store import EmbeddedStore, GraphStore


def is_remote(location: str | Path) -> bool:
    return str(location).startswith(("http://", "https://"))


def _note(text: str) -> None:
    print(f"bimloc: note: {text}", file=sys.stderr, flush=True)


def open_store(
    location: str | Path, read_only: bool = False, note: Callable[[str], None] = _note
) -> GraphStore:
    """The store at ``location`` (see the module doc); ``note`` hears about a snapshot."""
    if is_remote(location):
        from bimloc.query.remote import RemoteConfig, RemoteStore

        return RemoteStore(str(location), cfg=RemoteConfig.from_toml())
    from bimloc.query.geosparql import GeoSparqlStore

    if read_only and not Path(location).is_dir():
        raise BimlocError("no store here (create one with `bimloc ingest` or `bimloc load`)", location)
    try:
        store = EmbeddedStore(location)
    except StoreBusyError:
        if not read_only:
            raise
        note(f"{location} is owned by another process; reading a snapshot")
        store = EmbeddedStore(location, read_only=True)
    return GeoSparqlStore(store)


@contextmanager
def opened(location: str | Path, read_only: bool = False) -> Iterator[GraphStore]:
    """:func:`open_store` that always closes (releasing the store's lock for the next command)."""
    store = open_store(location, read_only)
    try:
        yield store
    finally:
        store.close()
        # pyoxigraph result iterators keep the store (and its lock) alive; one caught in a
        # reference cycle would hold the lock until the next collection.
        gc.collect()
