"""Query results as bytes in the standard formats, with a time and a size limit.

pyoxigraph writes every format itself. Results stream through a sink that counts rows and
watches the clock, so a result too large or too slow is stopped while it is being produced:
solutions are written as TSV (one line per row, terms in N-Triples syntax, lossless), then, if
another format was asked for, parsed back and written by pyoxigraph in that format. Graph
results go the same way through N-Triples.

What this cannot stop: pyoxigraph has no cancellation, so a query that computes for a long
time *before its first row* (a big ORDER BY, GROUP BY or COUNT) runs until it yields that row;
the sink then stops it. The endpoint answers at the deadline anyway (see ``server``).
"""

from __future__ import annotations

import json
import time
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import pyoxigraph as ox

from bimloc.core.errors import BimlocError
from bimloc.query.store import GraphStore, Stream, Term

SOLUTION_FORMATS = {
    "json": ox.QueryResultsFormat.JSON,
    "xml": ox.QueryResultsFormat.XML,
    "csv": ox.QueryResultsFormat.CSV,
    "tsv": ox.QueryResultsFormat.TSV,
}
GRAPH_FORMATS = {
    "ttl": ox.RdfFormat.TURTLE,
    "nt": ox.RdfFormat.N_TRIPLES,
    "xml": ox.RdfFormat.RDF_XML,
    "json": ox.RdfFormat.JSON_LD,
}


class QueryLimitError(BimlocError):
    """A query went over its time or result-size limit; ``kind`` is "timeout" or "size"."""

    def __init__(self, kind: str, message: str) -> None:
        self.kind = kind
        super().__init__(message)


@dataclass(frozen=True, slots=True)
class Limits:
    """``None`` means unlimited. ``deadline`` is a ``time.monotonic()`` instant."""

    max_results: int | None = None
    deadline: float | None = None
    timeout_s: float | None = None  # only for the message

    @classmethod
    def of(cls, timeout_s: float | None, max_results: int | None, named_s: float | None = None) -> Limits:
        """Limits starting now: the deadline ``timeout_s`` seconds away (None: no time limit).
        ``named_s`` is the limit the message names where ``timeout_s`` is only what is left of
        it (a worker gets the request's limit less its wait for the worker)."""
        deadline = time.monotonic() + timeout_s if timeout_s else None
        return cls(max_results, deadline, named_s or timeout_s)

    def check_time(self) -> None:
        """Raise :class:`QueryLimitError` once the deadline has passed."""
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise QueryLimitError("timeout", f"query exceeded its time limit of {self.timeout_s:g} s")


@dataclass(frozen=True, slots=True)
class Serialized:
    """A query result written out for the endpoint: the bytes, their media type, the result's kind
    and how many rows or triples it holds."""

    data: bytes
    media_type: str
    kind: str  # "solutions" | "boolean" | "graph"
    count: int  # rows or triples (1 for a boolean)


class _Sink:
    """A write target for pyoxigraph that stops the serialisation at a limit by raising."""

    def __init__(self, limits: Limits, header_lines: int) -> None:
        self.limits = limits
        self.parts: list[bytes] = []
        self.lines = -header_lines

    def write(self, chunk: bytes) -> int:
        b = bytes(chunk)
        self.parts.append(b)
        self.lines += b.count(b"\n")
        m = self.limits.max_results
        if m is not None and self.lines > m:
            raise QueryLimitError("size", f"result has more than {m} rows/triples (the limit)")
        self.limits.check_time()
        return len(b)

    def flush(self) -> None:
        return None

    @property
    def data(self) -> bytes:
        return b"".join(self.parts)


def _pick(table: Mapping[str, object], fmt: str, what: str) -> object:
    if fmt not in table:
        raise BimlocError(f"format {fmt!r} is not available for {what} (use one of: {', '.join(table)})")
    return table[fmt]


def solutions_from_tsv(tsv: bytes, fmt: str, count: int) -> Serialized:
    """A worker's solutions (SPARQL TSV, lossless) in the format the client asked for."""
    rf = SOLUTION_FORMATS[fmt]
    if rf == ox.QueryResultsFormat.TSV:
        return Serialized(tsv, rf.media_type, "solutions", count)
    parsed = ox.parse_query_results(tsv, ox.QueryResultsFormat.TSV)
    return Serialized(parsed.serialize(format=rf), rf.media_type, "solutions", count)


def graph_from_ntriples(nt: bytes, fmt: str, count: int) -> Serialized:
    """A worker's triples (N-Triples, lossless) in the format the client asked for (Turtle with the
    prefixes it uses)."""
    gf = GRAPH_FORMATS[fmt]
    if gf == ox.RdfFormat.N_TRIPLES:
        return Serialized(nt, gf.media_type, "graph", count)
    triples = list(ox.parse(nt, ox.RdfFormat.N_TRIPLES))
    prefixes = prefixes_for(triples) if gf == ox.RdfFormat.TURTLE else None
    data = ox.serialize(triples, format=gf, prefixes=prefixes)
    return Serialized(data or b"", gf.media_type, "graph", count)


def prefixes_for(triples: list) -> dict[str, str]:
    """bimloc's prefixes whose namespaces the triples use (no unused ``@prefix`` lines)."""
    from bimloc import ontology

    used = {
        t.value
        for tr in triples
        for t in (tr.subject, tr.predicate, tr.object)
        if isinstance(t, ox.NamedNode)
    }
    return {p: ns for p, ns in ontology.PREFIXES.items() if any(u.startswith(ns) for u in used)}


def evaluate(
    store: GraphStore,
    sparql: str,
    fmt: str,
    bindings: Mapping[str, Term] | None = None,
    limits: Limits = Limits(),
) -> Serialized:
    """Run a query on any store and serialise it in ``fmt`` within ``limits``: the store
    streams TSV / SPARQL-JSON / N-Triples into a sink that stops at a limit, and pyoxigraph
    converts that to the asked format."""
    return serialize(store.stream(sparql, bindings, timeout_s=limits.timeout_s), fmt, limits)


def serialize(result: Stream, fmt: str, limits: Limits = Limits()) -> Serialized:
    """A streamed result in ``fmt`` (json|xml|csv|tsv for solutions and booleans;
    ttl|nt|xml|json(-ld) for graphs), stopped at ``limits``."""
    if result.kind == "boolean":
        rf = _pick(SOLUTION_FORMATS, fmt, "an ASK result")
        sink = _Sink(Limits(), header_lines=0)
        result.write_to(sink)
        value = ox.parse_query_results(sink.data, ox.QueryResultsFormat.JSON)
        return Serialized(value.serialize(format=rf), rf.media_type, "boolean", 1)
    if result.kind == "solutions":
        _pick(SOLUTION_FORMATS, fmt, "SELECT results")
        sink = _Sink(limits, header_lines=1)
        result.write_to(sink)
        return solutions_from_tsv(sink.data, fmt, max(sink.lines, 0))
    _pick(GRAPH_FORMATS, fmt, "CONSTRUCT/DESCRIBE results")
    sink = _Sink(limits, header_lines=0)
    result.write_to(sink)
    return graph_from_ntriples(sink.data, fmt, sink.lines)


def compact(term: Term | None) -> str:
    """A term as a person reads it: prefixed IRIs, bare literal values."""
    if term is None:
        return ""
    if isinstance(term, ox.NamedNode):
        from bimloc import ontology

        for p, ns in ontology.PREFIXES.items():
            if term.value.startswith(ns) and len(term.value) > len(ns):
                return f"{p}:{term.value[len(ns) :]}"
        return term.value
    if isinstance(term, ox.Literal):
        return term.value
    return str(term)


def rows_of(ser: Serialized) -> tuple[list[str], list[list[Term | None]]]:
    """(variables, rows) of serialised solutions (any format pyoxigraph reads back)."""
    fmt = next(f for f in SOLUTION_FORMATS.values() if ser.media_type == f.media_type)
    parsed = ox.parse_query_results(ser.data, fmt)
    if isinstance(parsed, ox.QueryBoolean):
        return ["result"], [[ox.Literal(bool(parsed))]]
    names = [v.value for v in parsed.variables]
    return names, [[s[n] for n in names] for s in parsed]


def table(ser: Serialized, title: str | None = None):  # -> rich.table.Table
    """A rich table of solutions or triples, for terminals."""
    from rich.table import Table

    if ser.kind == "graph":
        names = ["subject", "predicate", "object"]
        data = [[t.subject, t.predicate, t.object] for t in ox.parse(ser.data, ox.RdfFormat.N_TRIPLES)]
    else:
        names, data = rows_of(ser)
    out = Table(*names, title=title, caption=f"{len(data)} row(s)")
    for row in data:
        out.add_row(*(compact(t) for t in row))
    return out


def _static_row(f: Any, wkt: str) -> dict:
    return {
        "feature": f.iri,
        "kind": f.kind,
        "element": f.element,
        "elements": list(f.elements) or [f.element],
        "globalId": f.global_id,
        "ifcClass": f.ifc_class,
        "glass": f.glass,
        "wkt": wkt,
    }


def feature_rows(features: list, x: float, y: float) -> list[dict]:
    """The robot query's answer as JSON-ready rows (``MapFeature`` -> dict), nearest first."""
    import shapely

    geoms = [f.geometry for f in features]  # one vectorised call each, not one per feature
    wkts = shapely.to_wkt(geoms, rounding_precision=-1).tolist() if geoms else []
    dists = shapely.distance(geoms, shapely.Point(x, y)).tolist() if geoms else []
    out = [{**_static_row(f, w), "distance": float(d)} for f, w, d in zip(features, wkts, dists, strict=True)]
    return sorted(out, key=lambda r: (r["distance"], r["feature"]))


# a feature's row without its distance, as JSON, by the feature's identity; each entry goes
# when its feature does (the rows of a replaced map with the map), so an id is never reused
# while its entry is here
_ROW_JSON: dict[int, tuple[weakref.ref, str]] = {}


def _row_json(f: Any) -> str:
    """``f``'s row as JSON up to its distance's value, made on the feature's first answer."""
    key = id(f)
    hit = _ROW_JSON.get(key)
    if hit is None:
        text = json.dumps(_static_row(f, f.geometry.wkt), ensure_ascii=False, separators=(",", ":"))
        ref = weakref.ref(f, lambda _dead: _ROW_JSON.pop(key, None))
        hit = _ROW_JSON[key] = (ref, text[:-1] + ',"distance":')
    return hit[1]


def feature_rows_json(features: list, x: float, y: float) -> str:
    """:func:`feature_rows` as a JSON array, exactly as ``json.dumps(rows, ensure_ascii=False,
    separators=(",", ":"))`` writes it, from each feature's row made once (its WKT and
    attributes do not change while the feature lives): only the distance is new per answer."""
    import shapely

    if not features:
        return "[]"
    parts = [_row_json(f) for f in features]
    dists = shapely.distance([f.geometry for f in features], shapely.Point(x, y)).tolist()
    order = sorted(range(len(features)), key=lambda i: (dists[i], features[i].iri))
    return "[" + ",".join(f"{parts[i]}{float(dists[i])!r}}}" for i in order) + "]"
