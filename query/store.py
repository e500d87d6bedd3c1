"""Stores behind one interface, so every layer above speaks SPARQL and RDF terms only.

Results use pyoxigraph terms (``NamedNode``, ``Literal``, ``BlankNode``) whatever the backend:
:meth:`GraphStore.select` gives ``{variable: term}`` rows, :meth:`~GraphStore.ask` a bool,
:meth:`~GraphStore.construct` triples, and :meth:`~GraphStore.stream` the serialised result for
the endpoint. Values that come from users are always passed as ``bindings`` (terms), never
spliced. :meth:`~GraphStore.commit` is the one way a model's graphs become visible: the store
writes the catalog entry as the commit marker and undoes a half-done commit when it reopens.
"""

from __future__ import annotations

import re
import threading
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import pyoxigraph as ox

from bimloc.core.errors import BimlocError, StoreBusyError
from bimloc.query import batch, commit
from bimloc.query.commit import STAGING
from bimloc.query.sparqltext import describe_syntax_error, has_from, query_form

Term = ox.NamedNode | ox.Literal | ox.BlankNode
Row = dict[str, Term]
Bindings = Mapping[str, Term] | None
ResultKind = Literal["solutions", "boolean", "graph"]
DEFAULT_GRAPH = ""  # the store's own default graph, where a graph IRI is expected


@dataclass(frozen=True, slots=True)
class Dataset:
    """The RDF dataset of one query (the protocol's ``default-graph-uri``/``named-graph-uri``,
    like ``FROM``/``FROM NAMED``). ``None`` for a part not given; as in SPARQL, naming only one
    part leaves the other empty."""

    default: tuple[str, ...] | None = None
    named: tuple[str, ...] | None = None

    def __bool__(self) -> bool:
        return self.default is not None or self.named is not None

    def arguments(self) -> dict[str, list[ox.NamedNode]]:
        """pyoxigraph's ``default_graph``/``named_graphs`` query arguments."""
        return {
            "default_graph": [ox.NamedNode(g) for g in self.default or ()],
            "named_graphs": [ox.NamedNode(g) for g in self.named or ()],
        }


class Writable(Protocol):
    """Where a result is streamed to (a file, or a sink that stops at a limit by raising)."""

    def write(self, chunk: bytes, /) -> int: ...


@dataclass(frozen=True, slots=True)
class Stream:
    """A query result not yet serialised. ``write_to(out)`` writes it in the interchange
    format of its kind: solutions as SPARQL TSV, a boolean as SPARQL JSON, a graph as
    N-Triples (all lossless), chunk by chunk, so ``out`` can stop a large result early."""

    kind: ResultKind
    write_to: Callable[[Writable], None]


@runtime_checkable
class GraphStore(Protocol):
    """What every backend offers. ``location`` is the path or URL it was opened from.

    The default graph of a query is the union of all graphs (the models and the map live in
    named graphs). Queries of the wrong form for the method (an ASK given to ``select``) are
    refused with a :class:`BimlocError`."""

    location: str
    read_only: bool  # writes are refused (a snapshot of a store another process owns)

    @property
    def generation(self) -> int | None:
        """A counter bumped by every write, when this process owns the store (every write goes
        through this object, and :meth:`quads` scans are in-process and cheap); ``None`` when
        others may write it (a remote endpoint): caches then ask the data for a version."""
        ...

    @property
    def map_generation(self) -> int | None:
        """A counter bumped by every write that may change the map (features, geometry,
        storeys, switches, models), not by a batch of associations into a run graph
        (:func:`bimloc.query.batch.touches_map`); what the map caches key on. ``None`` where
        :attr:`generation` is."""
        ...

    @property
    def index_generation(self) -> int | None:
        """As :attr:`map_generation`, but kept by a switch (``switch_update``): what the spatial
        indexes (features, geometry, storeys) key on. ``None`` where :attr:`generation` is."""
        ...

    def select(self, sparql: str, bindings: Bindings = None) -> list[Row]:
        """Rows of a SELECT; an unbound variable is absent from its row."""
        ...

    def ask(self, sparql: str, bindings: Bindings = None) -> bool: ...

    def construct(self, sparql: str, bindings: Bindings = None) -> list[ox.Triple]:
        """Triples of a CONSTRUCT or DESCRIBE."""
        ...

    def stream(
        self,
        sparql: str,
        bindings: Bindings = None,
        timeout_s: float | None = None,
        dataset: Dataset | None = None,
    ) -> Stream:
        """Any query form, for serialising with limits (:mod:`bimloc.query.results`), over
        ``dataset`` if given (else the union default graph, or the query's ``FROM``)."""
        ...

    def quads(
        self,
        subject: Term | None = None,
        predicate: ox.NamedNode | None = None,
        obj: Term | None = None,
        graph: ox.NamedNode | None = None,
    ) -> Iterator[ox.Quad]:
        """The quads matching a pattern (``None`` matches anything) in any named graph, or in
        ``graph``."""
        ...

    def update(self, sparql: str, bindings: Bindings = None) -> object:
        """One SPARQL Update request, applied atomically."""
        ...

    def switch_update(self, sparql: str, bindings: Bindings = None) -> object:
        """As :meth:`update`, for an update that changes only which features are perceivable
        (:mod:`bimloc.query.toggle`): a store with spatial indexes keeps them through it."""
        ...

    def load(self, data: bytes, fmt: ox.RdfFormat, graph: str | None = None) -> object:
        """Add a serialised RDF file in one transaction (to ``graph`` if it holds triples)."""
        ...

    def add_quads(self, quads: Iterable[ox.Quad], batch_id: str | None = None) -> bool:
        """Add quads in one transaction. With ``batch_id`` (:mod:`bimloc.query.batch`) the
        batch is recorded in that transaction and a batch already recorded is skipped, so a
        retry cannot store it twice. Returns whether the quads were added now."""
        ...

    def replace_graphs(
        self, graphs: Mapping[str, bytes], fmt: ox.RdfFormat = ox.RdfFormat.N_TRIPLES
    ) -> object:
        """Replace each named graph by the given serialised triples; readers see all the old
        graphs or all the new ones."""
        ...

    def commit(self, subject: str, graphs: Mapping[str, bytes], entry: bytes) -> str:
        """Make ``graphs`` (graph IRI -> N-Triples) the content of the catalogued ``subject``
        and ``entry`` (N-Triples, its ``CATALOG_GRAPH`` record with ``blc:complete``) its
        record, so that the subject is listed exactly when its graphs are complete. Returns
        how: "bulk" (first commit), "diff" (one update of the difference) or "remote"."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class OwnedStore(GraphStore, Protocol):
    """A store this process owns and writes (:class:`EmbeddedStore`, or the GeoSPARQL wrapper
    around one): what ``bimloc serve`` needs for its idempotent writes.

    Every write takes an optional ``batch_id`` (:mod:`bimloc.query.batch`): the id is recorded in
    the write's own transaction, a write whose id is already recorded changes nothing, and each
    returns whether it ran now. :class:`~bimloc.query.remote.RemoteStore` is a
    :class:`GraphStore` only: its one idempotent write is :meth:`GraphStore.add_quads` (one
    conditional update, then an ASK whether the record names that request, since a SPARQL
    endpoint answers a skipped insert as it answers an applied one)."""

    def update(self, sparql: str, bindings: Bindings = None, batch_id: str | None = None) -> bool: ...

    def load(
        self, data: bytes, fmt: ox.RdfFormat, graph: str | None = None, batch_id: str | None = None
    ) -> bool: ...

    def replace_graphs(
        self,
        graphs: Mapping[str, bytes],
        fmt: ox.RdfFormat = ox.RdfFormat.N_TRIPLES,
        batch_id: str | None = None,
    ) -> bool: ...

    def batch_applied(self, batch_id: str) -> bool:
        """Whether the batch ``batch_id`` is recorded in the store."""
        ...

    def add_batches(self, batches: Sequence[tuple[Iterable[ox.Quad], str]]) -> list[bool]:
        """Add several batches (quads, batch id) in ONE transaction, each with its record: one
        disk sync for all. A batch whose id is recorded already, or came earlier in
        ``batches``, is skipped; each is whole or absent and stored once. Returns, per batch,
        whether it was added now (:meth:`GraphStore.add_quads` with a ``batch_id`` is one)."""
        ...


def bind(bindings: Bindings) -> dict[ox.Variable, Term] | None:
    """``{"name": term}`` as pyoxigraph ``substitutions``."""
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


def wrong_form(expected: str, sparql: str) -> BimlocError:
    return BimlocError(f"expected a {expected} query, got {query_form(sparql)}")


def move(staging: str, graph: str) -> str:
    """The update that makes ``staging`` the content of ``graph`` (:data:`DEFAULT_GRAPH`: the
    store's default graph)."""
    if graph == DEFAULT_GRAPH:
        return f"DROP SILENT DEFAULT ; MOVE SILENT GRAPH <{staging}> TO DEFAULT"
    return f"DROP SILENT GRAPH <{graph}> ; MOVE SILENT GRAPH <{staging}> TO GRAPH <{graph}>"


def staged_swap(graphs: Mapping[str, bytes], put: Callable[[str, bytes], None]) -> str:
    """Put each graph under a fresh staging name (``put(name, data)``) and return the ONE
    update that moves them all in; a crash before the swap leaves only staging graphs, which a
    reopened store drops."""
    staged = {}
    for g, data in graphs.items():
        s = f"{STAGING}{uuid.uuid4().hex}"
        put(s, data)
        staged[g] = s
    return " ;\n".join(move(s, g) for g, s in staged.items())


class EmbeddedStore:
    """An on-disk (or, with ``path=None``, in-memory) pyoxigraph store owned by this process.

    pyoxigraph takes an exclusive lock on a read-write store: a second writer fails, and we say
    so as :class:`StoreBusyError` (go through the owner, e.g. ``bimloc serve``). Every
    read-write open undoes what a writer killed mid-commit left (:mod:`bimloc.query.commit`).
    ``functions`` are SPARQL extension functions (IRI -> callable on terms)."""

    def __init__(
        self,
        path: str | Path | None = None,
        read_only: bool = False,
        functions: Mapping[ox.NamedNode, Callable[..., Term | None]] | None = None,
    ) -> None:
        self.location = str(path) if path is not None else ":memory:"
        self.read_only = read_only and path is not None
        self._functions = dict(functions or {})
        self._generation = 0
        self._map_generation = 0
        self._index_generation = 0
        self._writing = threading.Lock()
        try:
            if path is None:
                self._store = ox.Store()
            elif read_only:
                self._store = ox.Store.read_only(str(path))
            else:
                Path(path).mkdir(parents=True, exist_ok=True)
                self._store = ox.Store(str(path))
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
            commit.recover(self._store)

    @property
    def generation(self) -> int:
        return self._generation

    @property
    def map_generation(self) -> int:
        return self._map_generation

    @property
    def index_generation(self) -> int:
        return self._index_generation

    def _wrote(self, map_too: bool = True, index_too: bool = True) -> None:
        self._generation += 1
        if map_too:
            self._map_generation += 1
        if map_too and index_too:
            self._index_generation += 1

    def add_functions(self, table: Mapping[ox.NamedNode, Callable[..., Term | None]]) -> None:
        """Register SPARQL extension functions (IRI -> callable on terms) for later queries."""
        self._functions.update(table)

    # -- reading ---------------------------------------------------------------------------
    def _query(
        self, sparql: str, bindings: Bindings, dataset: Dataset | None = None
    ) -> ox.QuerySolutions | ox.QueryBoolean | ox.QueryTriples:
        # pyoxigraph's union flag overrides a query's own FROM clauses: set it only without them
        scope = dataset.arguments() if dataset else {"use_default_graph_as_union": not has_from(sparql)}
        try:
            return self._store.query(
                sparql, substitutions=bind(bindings), custom_functions=self._functions or None, **scope
            )
        except SyntaxError as exc:
            raise BimlocError(describe_syntax_error(exc, sparql)) from None

    # A pyoxigraph result holds the store open and may only be dropped on the thread that made
    # it: each method below consumes it before returning, so no caller's frame keeps it.
    def select(self, sparql: str, bindings: Bindings = None) -> list[Row]:
        res = self._query(sparql, bindings)
        if not isinstance(res, ox.QuerySolutions):
            raise wrong_form("SELECT", sparql)
        return rows(res)

    def ask(self, sparql: str, bindings: Bindings = None) -> bool:
        res = self._query(sparql, bindings)
        if not isinstance(res, ox.QueryBoolean):
            raise wrong_form("ASK", sparql)
        return bool(res)

    def construct(self, sparql: str, bindings: Bindings = None) -> list[ox.Triple]:
        res = self._query(sparql, bindings)
        if not isinstance(res, ox.QueryTriples):
            raise wrong_form("CONSTRUCT or DESCRIBE", sparql)
        return list(res)

    def stream(
        self,
        sparql: str,
        bindings: Bindings = None,
        timeout_s: float | None = None,
        dataset: Dataset | None = None,
    ) -> Stream:
        res = self._query(sparql, bindings, dataset)
        if isinstance(res, ox.QuerySolutions):
            return Stream("solutions", lambda out: res.serialize(out, ox.QueryResultsFormat.TSV))
        if isinstance(res, ox.QueryBoolean):
            data = res.serialize(format=ox.QueryResultsFormat.JSON)
            return Stream("boolean", lambda out: out.write(data))
        return Stream("graph", lambda out: res.serialize(out, ox.RdfFormat.N_TRIPLES))

    def quads(
        self,
        subject: Term | None = None,
        predicate: ox.NamedNode | None = None,
        obj: Term | None = None,
        graph: ox.NamedNode | None = None,
    ) -> Iterator[ox.Quad]:
        return self._store.quads_for_pattern(subject, predicate, obj, graph)

    # -- writing ---------------------------------------------------------------------------
    def switch_update(self, sparql: str, bindings: Bindings = None) -> bool:
        """An update that changes only which features are perceivable (``blc:perceivable_by``,
        ``blc:disabledFor``) and the toggle graph (:mod:`bimloc.query.toggle`): the spatial
        indexes are kept (:attr:`index_generation`), the perceivable sets are not."""
        return self.update(sparql, bindings, None, index_too=False)

    def update(
        self, sparql: str, bindings: Bindings = None, batch_id: str | None = None, index_too: bool = True
    ) -> bool:
        """As :meth:`GraphStore.update`; with ``batch_id`` the batch record is inserted by the
        same request (after the caller's operations) and a recorded batch is skipped: returns
        whether the update ran now."""
        # pyoxigraph's update() has no ``substitutions``: each bound variable is replaced by the
        # term as pyoxigraph itself serialises it (escaped N-Triples syntax), never by user text.
        for name, term in (bindings or {}).items():
            sparql = re.sub(rf"[?$]{re.escape(name.lstrip('?$'))}\b", lambda _m, t=term: str(t), sparql)
        with self._writing:
            if batch_id is not None:
                if self.batch_applied(batch_id):
                    return False
                sparql = f"{sparql}\n;\n{batch.record_update(batch_id)}"
            try:
                self._store.update(sparql, custom_functions=self._functions or None)
                self._wrote(index_too=index_too)
            except SyntaxError as exc:
                raise BimlocError(describe_syntax_error(exc, sparql)) from None
        return True

    def replace_graphs(
        self,
        graphs: Mapping[str, bytes],
        fmt: ox.RdfFormat = ox.RdfFormat.N_TRIPLES,
        batch_id: str | None = None,
    ) -> bool:
        # Each load() is its own transaction, so graphs are staged under temporary names and then
        # swapped in by one multi-operation update (SPARQL Update requests are atomic here),
        # which also inserts the batch record when there is one.
        with self._writing:
            if batch_id is not None and self.batch_applied(batch_id):
                return False
            swap = staged_swap(
                graphs, lambda s, data: self._store.load(data, format=fmt, to_graph=ox.NamedNode(s))
            )
            if batch_id is not None:
                swap = f"{swap} ;\n{batch.record_update(batch_id)}"
            self._store.update(swap)
            self._store.flush()
            self._wrote()
        return True

    def commit(self, subject: str, graphs: Mapping[str, bytes], entry: bytes) -> str:
        try:
            return commit.commit_embedded(self._store, subject, graphs, entry)
        finally:
            self._wrote()  # caches (spatial index) key on it

    def add_quads(self, quads: Iterable[ox.Quad], batch_id: str | None = None) -> bool:
        if batch_id is not None:
            return self.add_batches([(quads, batch_id)])[0]
        with self._writing:
            self._extend(list(quads))
        return True

    def add_batches(self, batches: Sequence[tuple[Iterable[ox.Quad], str]]) -> list[bool]:
        added: list[bool] = []
        quads: list[ox.Quad] = []
        seen: set[str] = set()
        with self._writing:  # the checks and the write as one step for this process's threads
            for qs, batch_id in batches:
                fresh = batch_id not in seen and not self.batch_applied(batch_id)
                seen.add(batch_id)
                added.append(fresh)
                if fresh:
                    qs = list(qs)
                    quads += qs
                    quads += batch.record(batch_id, len(qs))
            if quads:
                self._extend(quads)
        return added

    def _extend(self, quads: list[ox.Quad]) -> None:
        """One transaction: the quads (and their batch records), or nothing (holding ``_writing``)."""
        map_too = batch.touches_map(quads, self._store.quads_for_pattern)
        self._store.extend(quads)
        self._wrote(map_too)

    def load(
        self, data: bytes, fmt: ox.RdfFormat, graph: str | None = None, batch_id: str | None = None
    ) -> bool:
        """As :meth:`GraphStore.load`; with ``batch_id`` the file is parsed here and added with
        its batch record in one transaction (:meth:`add_quads`): returns whether it was added."""
        if batch_id is not None:
            target = ox.NamedNode(graph) if graph else None
            try:
                parsed = [
                    ox.Quad(q.subject, q.predicate, q.object, target or q.graph_name)
                    for q in ox.parse(data, format=fmt)
                ]
            except SyntaxError as exc:
                raise BimlocError(f"not valid {fmt.name}: {exc}") from None
            return self.add_quads(parsed, batch_id)
        try:
            self._store.load(data, format=fmt, to_graph=ox.NamedNode(graph) if graph else None)
        except SyntaxError as exc:
            raise BimlocError(f"not valid {fmt.name}: {exc}") from None
        self._wrote()
        return True

    def batch_applied(self, batch_id: str) -> bool:
        """Whether the batch ``batch_id`` is recorded (a caller checking before a write holds
        ``_writing``, or is the only writer, as the endpoint's write lock makes it)."""
        node = batch.batch_node(batch_id)
        pattern = (node, batch.RDF_TYPE, batch.WRITE_BATCH, batch.BATCH_GRAPH)
        return next(iter(self._store.quads_for_pattern(*pattern)), None) is not None

    def close(self) -> None:
        if not self.read_only:  # a read-only store cannot flush
            self._store.flush()
        del self._store
