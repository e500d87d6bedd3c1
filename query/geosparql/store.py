"""GeoSPARQL as a store around an embedded one: the ``geof:`` functions registered on it, and
every query first rewritten to answer spatial FILTERs and topology properties from the index.

A remote endpoint has its own GeoSPARQL engine, so only embedded stores are wrapped. Writes and
scans go to the inner store unchanged; results are those of the plain query (the rewrite only
narrows candidates), so a caller cannot tell the wrapper from the store except by speed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from typing import Protocol

import pyoxigraph as ox

from bimloc.query.geosparql.functions import functions
from bimloc.query.store import Bindings, Dataset, OwnedStore, Row, Stream, Term


class Extensible(OwnedStore, Protocol):
    """A store that evaluates SPARQL extension functions itself (an embedded one)."""

    def add_functions(self, table: Mapping[ox.NamedNode, Callable[..., Term | None]]) -> None: ...


class GeoSparqlStore:
    """``inner`` with GeoSPARQL; ``rewrite=False`` registers the functions only (every FILTER
    then calls them on each geometry: the reference the rewrite is tested against)."""

    def __init__(self, inner: Extensible, rewrite: bool = True) -> None:
        inner.add_functions(functions())
        self.inner = inner
        self.rewrite = rewrite
        self.location = inner.location
        self.read_only = inner.read_only

    @property
    def generation(self) -> int:
        return self.inner.generation

    @property
    def map_generation(self) -> int:
        return self.inner.map_generation

    @property
    def index_generation(self) -> int:
        return self.inner.index_generation

    def switch_update(self, sparql: str, bindings: Bindings = None) -> bool:
        return self.inner.switch_update(sparql, bindings)

    def _text(self, sparql: str, bindings: Bindings) -> str:
        if not self.rewrite:
            return sparql
        from bimloc.query.geosparql.properties import rewrite_properties
        from bimloc.query.rewrite import rewrite as rewrite_filters

        return rewrite_filters(self, rewrite_properties(self, sparql), bindings)

    def select(self, sparql: str, bindings: Bindings = None) -> list[Row]:
        return self.inner.select(self._text(sparql, bindings), bindings)

    def ask(self, sparql: str, bindings: Bindings = None) -> bool:
        return self.inner.ask(self._text(sparql, bindings), bindings)

    def construct(self, sparql: str, bindings: Bindings = None) -> list[ox.Triple]:
        return self.inner.construct(self._text(sparql, bindings), bindings)

    def stream(
        self,
        sparql: str,
        bindings: Bindings = None,
        timeout_s: float | None = None,
        dataset: Dataset | None = None,
    ) -> Stream:
        return self.inner.stream(self._text(sparql, bindings), bindings, timeout_s, dataset)

    def quads(
        self,
        subject: Term | None = None,
        predicate: ox.NamedNode | None = None,
        obj: Term | None = None,
        graph: ox.NamedNode | None = None,
    ) -> Iterator[ox.Quad]:
        return self.inner.quads(subject, predicate, obj, graph)

    def update(self, sparql: str, bindings: Bindings = None, batch_id: str | None = None) -> bool:
        return self.inner.update(sparql, bindings, batch_id)

    def load(
        self, data: bytes, fmt: ox.RdfFormat, graph: str | None = None, batch_id: str | None = None
    ) -> bool:
        return self.inner.load(data, fmt, graph, batch_id)

    def add_quads(self, quads: Iterable[ox.Quad], batch_id: str | None = None) -> bool:
        return self.inner.add_quads(quads, batch_id)

    def replace_graphs(
        self,
        graphs: Mapping[str, bytes],
        fmt: ox.RdfFormat = ox.RdfFormat.N_TRIPLES,
        batch_id: str | None = None,
    ) -> bool:
        return self.inner.replace_graphs(graphs, fmt, batch_id)

    def batch_applied(self, batch_id: str) -> bool:
        return self.inner.batch_applied(batch_id)

    def add_batches(self, batches: Sequence[tuple[Iterable[ox.Quad], str]]) -> list[bool]:
        return self.inner.add_batches(batches)

    def commit(self, subject: str, graphs: Mapping[str, bytes], entry: bytes) -> str:
        return self.inner.commit(subject, graphs, entry)

    def close(self) -> None:
        self.inner.close()
