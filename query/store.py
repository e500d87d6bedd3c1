"""Stores behind one small interface, so every layer above speaks SPARQL and RDF terms only.

Results use pyoxigraph terms (``NamedNode``, ``Literal``, ``BlankNode``) whatever the backend:
a SELECT gives a list of ``{variable: term}`` rows, ASK a bool, CONSTRUCT/DESCRIBE a list of
triples. Values that come from users are always passed as ``bindings`` (terms), never spliced.
"""

from __future__ import annotations

import re
import uuid
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Protocol, runtime_checkable

import pyoxigraph as ox

from bimloc import ontology as O
from bimloc.errors import BimlocError, StoreBusyError
from bimloc.query.sparqltext import describe_syntax_error

Term = ox.NamedNode | ox.Literal | ox.BlankNode
Row = dict[str, Term]
Result = list[Row] | bool | list[ox.Triple]
STAGING = "urn:bimloc:staging:"
# Catalog link from a model to a graph a first ingest is still loading (see ``recover``).
PENDING_GRAPH = ox.NamedNode(O.PENDING_GRAPH)
_CATALOG = ox.NamedNode(O.CATALOG_GRAPH)
_COMPLETE = ox.NamedNode(O.COMPLETE)


@runtime_checkable
class GraphStore(Protocol):
    """What every backend offers. ``location`` is the path or URL it was opened from."""

    location: str

    def query(self, sparql: str, bindings: Mapping[str, Term] | None = None) -> Result: ...

    def update(self, sparql: str, bindings: Mapping[str, Term] | None = None) -> None: ...

    def replace_graphs(self, graphs: Mapping[str, bytes], fmt: ox.RdfFormat = ox.RdfFormat.N_TRIPLES) -> None:
        """Atomically replace each named graph by the given serialised triples."""
        ...

    def add_quads(self, quads: Iterable[ox.Quad]) -> None:
        """Add quads in one transaction."""
        ...

    def close(self) -> None: ...


def _bind(bindings: Mapping[str, Term] | None) -> dict[ox.Variable, Term] | None:
    if not bindings:
        return None
    return {ox.Variable(k.lstrip("?$")): v for k, v in bindings.items()}


def rows(solutions: ox.QuerySolutions) -> list[Row]:
    names = [v.value for v in solutions.variables]
    out: list[Row] = []
    for s in solutions:
        row = {}
        for n in names:
            t = s[n]
            if t is not None:
                row[n] = t
        out.append(row)
    return out


def _materialise(res: ox.QuerySolutions | ox.QueryBoolean | ox.QueryTriples) -> Result:
    # A pyoxigraph result holds the store open and may only be dropped on the thread that made
    # it; as a parameter here it dies with this frame, even if a caller's frame is kept alive
    # (a stored traceback), which would otherwise hold it and drop it later on another thread.
    if isinstance(res, ox.QuerySolutions):
        return rows(res)
    if isinstance(res, ox.QueryBoolean):
        return bool(res)
    return list(res)


class EmbeddedStore:
    """An on-disk (or, with ``path=None``, in-memory) pyoxigraph store owned by this process.

    pyoxigraph takes an exclusive lock on a read-write store: a second writer fails, and we say
    so as :class:`StoreBusyError` (go through the owner, e.g. ``bimloc serve``)."""

    def __init__(self, path: str | Path | None = None, read_only: bool = False) -> None:
        self.location = str(path) if path is not None else ":memory:"
        self.read_only = read_only and path is not None
        self.custom_functions: dict[ox.NamedNode, object] = {}
        # Bumped on every write made through this object, so caches (the spatial index) know
        # when to refresh; one process owns a store, so this sees every write.
        self.generation = 0
        try:
            if path is None:
                self.store = ox.Store()
            elif read_only:
                self.store = ox.Store.read_only(str(path))
            else:
                Path(path).mkdir(parents=True, exist_ok=True)
                self.store = ox.Store(str(path))
        except OSError as exc:
            text = str(exc)
            if "lock" in text.lower():
                raise StoreBusyError(
                    "store is in use by another process (one process owns a store; "
                    "send queries and updates to it, e.g. `bimloc serve`)",
                    path,
                ) from None
            raise BimlocError(f"cannot open store: {text}", path) from None
        if path is not None and not read_only:
            self.recover()

    # -- reading ---------------------------------------------------------------------------
    def query(self, sparql: str, bindings: Mapping[str, Term] | None = None) -> Result:
        return _materialise(self.query_raw(sparql, bindings))

    def query_raw(
        self, sparql: str, bindings: Mapping[str, Term] | None = None
    ) -> ox.QuerySolutions | ox.QueryBoolean | ox.QueryTriples:
        """pyoxigraph's own lazy result, for streaming serialisation with limits (``results``).
        The default graph is the union of all graphs: the map and models live in named graphs."""
        try:
            return self.store.query(
                sparql,
                substitutions=_bind(bindings),
                custom_functions=self.custom_functions or None,
                use_default_graph_as_union=True,
            )
        except SyntaxError as exc:
            raise BimlocError(describe_syntax_error(exc, sparql)) from None

    # -- writing ---------------------------------------------------------------------------
    def update(self, sparql: str, bindings: Mapping[str, Term] | None = None) -> None:
        # pyoxigraph's update() has no ``substitutions``: each bound variable is replaced by the
        # term as pyoxigraph itself serialises it (escaped N-Triples syntax), never by user text.
        for name, term in (bindings or {}).items():
            sparql = re.sub(rf"[?$]{re.escape(name.lstrip('?$'))}\b", lambda _m, t=term: str(t), sparql)
        try:
            self.store.update(sparql, custom_functions=self.custom_functions or None)
            self.generation += 1
        except SyntaxError as exc:
            raise BimlocError(describe_syntax_error(exc, sparql)) from None

    def replace_graphs(self, graphs: Mapping[str, bytes], fmt: ox.RdfFormat = ox.RdfFormat.N_TRIPLES) -> None:
        # Each load() is its own transaction, so graphs are staged under temporary names and then
        # swapped in by one multi-operation update (SPARQL Update requests are atomic here). A
        # crash before the swap leaves only staging graphs, which ``drop_staging`` removes.
        staged = {}
        for g, data in graphs.items():
            s = f"{STAGING}{uuid.uuid4().hex}"
            self.store.load(data, format=fmt, to_graph=ox.NamedNode(s))
            staged[g] = s
        ops = [f"DROP SILENT GRAPH <{g}> ; MOVE SILENT GRAPH <{s}> TO GRAPH <{g}>" for g, s in staged.items()]
        self.store.update(" ;\n".join(ops))
        self.store.flush()
        self.generation += 1

    def drop_staging(self) -> None:
        """Remove staging graphs left by a crash mid-ingest (they were never visible as data)."""
        for g in list(self.store.named_graphs()):
            if isinstance(g, ox.NamedNode) and g.value.startswith(STAGING):
                self.store.remove_graph(g)

    def recover(self) -> None:
        """Undo what a writer killed mid-commit left (run by every read-write open): staging
        graphs, and the graphs of a first ingest that never got its catalog entry (it names
        them with ``PENDING_GRAPH`` before bulk-loading them; they were never listed)."""
        self.drop_staging()
        for q in list(self.store.quads_for_pattern(None, PENDING_GRAPH, None, _CATALOG)):
            if next(iter(self.store.quads_for_pattern(q.subject, _COMPLETE, None, _CATALOG)), None) is None:
                self.store.remove_graph(q.object)
            self.store.remove(q)

    def add_quads(self, quads: Iterable[ox.Quad]) -> None:
        self.store.extend(quads)
        self.generation += 1

    def load(self, data: bytes, fmt: ox.RdfFormat, graph: str | None = None) -> None:
        """Add a serialised RDF file in one transaction (to ``graph`` if it holds triples)."""
        try:
            self.store.load(data, format=fmt, to_graph=ox.NamedNode(graph) if graph else None)
        except SyntaxError as exc:
            raise BimlocError(f"not valid {fmt.name}: {exc}") from None
        self.generation += 1

    def close(self) -> None:
        if not self.read_only:  # a read-only store cannot flush
            self.store.flush()
        del self.store


def open_store(location: str | Path | None, read_only: bool = False) -> GraphStore:
    """``http(s)://...`` -> a remote SPARQL 1.1 endpoint; anything else -> an on-disk store."""
    if location is not None and str(location).startswith(("http://", "https://")):
        from bimloc.query.remote import RemoteStore

        return RemoteStore(str(location))
    return EmbeddedStore(location, read_only=read_only)
