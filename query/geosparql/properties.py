"""GeoSPARQL topology properties (``?f geo:sfWithin ?g``) and RDFS entailment.

pyoxigraph has no property functions, so a triple pattern whose predicate is a topology
relation (sf*, eh*, rcc8*) is rewritten into the asserted triple UNION the pairs the geometry
index computes, per the GeoSPARQL 1.0 query rewrite rule (requirements 28-30): feature-feature
through ``geo:hasDefaultGeometry``, feature-geometry, geometry-feature and geometry-geometry.
The pairs are computed with the STRtree when one side is constant and the relation implies
intersection, so a constant-subject pattern costs an index lookup, not a scan.

Only simple patterns are rewritten (``S P O`` between ``{``/``.`` and ``.``/``}``, the shape
the tokens show without ambiguity); others keep their asserted-only meaning.
"""

from __future__ import annotations

import re
from functools import lru_cache

import pyoxigraph as ox

from bimloc.ontology import GEO, RDF, RDFS
from bimloc.query.geosparql.functions import PREDICATES, RELATIONS, holds
from bimloc.query.index import GeometryIndex, geometry_index
from bimloc.query.sparqltext import Token, tokens
from bimloc.query.store import GraphStore

TOPOLOGY = frozenset({*RELATIONS, *PREDICATES})
DISJOINT = frozenset({"sfDisjoint", "ehDisjoint", "rcc8dc"})
MAX_PAIRS_SCAN = 5000  # objects: above this, a variable-variable disjointness is not inferred
_TERM = ("var", "iri", "pname")
_MENTION = re.compile("|".join(sorted(TOPOLOGY)))
_BEFORE = ("{", ".", "}")
_AFTER = (".", "}")


def _prefixes(toks: list[Token]) -> dict[str, str]:
    out = {}
    for a, b, c in zip(toks, toks[1:], toks[2:], strict=False):
        if a.kind == "word" and a.text.upper() == "PREFIX" and b.kind == "pname" and c.kind == "iri":
            out[b.text[:-1]] = c.text[1:-1]
    return out


def _iri(t: Token, prefixes: dict[str, str]) -> str | None:
    if t.kind == "iri":
        return t.text[1:-1]
    if t.kind == "pname" and ":" in t.text:
        p, local = t.text.split(":", 1)
        return prefixes[p] + local if p in prefixes else None
    return None


class _Objects:
    """Spatial objects of an index: IRI -> literal index, and the reverse."""

    def __init__(self, index: GeometryIndex) -> None:
        self.index = index
        self.of: dict[str, int] = {}
        for iri, ix in index.nodes.items():
            self.of[iri] = ix[0]
        for f, gs in index.defaults.items():
            hit = next((self.of[g] for g in gs if g in self.of), None)
            if hit is not None:
                self.of[f] = hit
        self.by_literal: dict[int, list[str]] = {}
        for iri, i in self.of.items():
            self.by_literal.setdefault(i, []).append(iri)

    def related(self, rel: str, iri: str, forward: bool) -> list[str]:
        """Objects ``o`` with ``iri rel o`` (forward) or ``o rel iri``."""
        i = self.of.get(iri)
        if i is None:
            return []
        g = self.index.geos[i]
        if rel in DISJOINT or g.geom.is_empty:
            pool = list(self.of)
        else:
            pool = [
                o
                for j in self.index.candidates(g.geom, g.frame, "intersects")
                for o in self.by_literal.get(int(j), [])
            ]
        out = []
        for o in pool:
            h = self.index.geos[self.of[o]]
            if h.frame == g.frame and (holds(rel, g.geom, h.geom) if forward else holds(rel, h.geom, g.geom)):
                out.append(o)
        return sorted(set(out))


@lru_cache(maxsize=8)
def _objects(index: GeometryIndex) -> _Objects:
    return _Objects(index)


def _triple_text(s: str, p: str, o: str) -> str:
    return f"{s} {p} {o}"


def _replacement(
    objs: _Objects, rel: str, s: Token, p: Token, o: Token, prefixes: dict[str, str]
) -> str | None:
    triple = _triple_text(s.text, p.text, o.text)
    s_iri, o_iri = _iri(s, prefixes), _iri(o, prefixes)
    if (s.kind != "var" and s_iri is None) or (o.kind != "var" and o_iri is None):
        return None
    if s_iri is not None and o_iri is not None:
        if o_iri not in objs.related(rel, s_iri, True):
            return None
        return f"{{ {triple} }} UNION {{ FILTER NOT EXISTS {{ {triple} }} }}"
    if s_iri is not None or o_iri is not None:
        var, const, forward = (o.text, s_iri, True) if s_iri is not None else (s.text, o_iri, False)
        vals = " ".join(f"<{x}>" for x in objs.related(rel, const, forward))  # type: ignore[arg-type]
        return f"{{ {triple} }} UNION {{ VALUES {var} {{ {vals} }} FILTER NOT EXISTS {{ {triple} }} }}"
    if len(objs.of) > MAX_PAIRS_SCAN and rel in DISJOINT:
        return None
    if s.text == o.text:
        vals = " ".join(f"<{x}>" for x in objs.of if x in objs.related(rel, x, True))
        return f"{{ {triple} }} UNION {{ VALUES {s.text} {{ {vals} }} FILTER NOT EXISTS {{ {triple} }} }}"
    pairs = " ".join(f"(<{a}> <{b}>)" for a in sorted(objs.of) for b in objs.related(rel, a, True))
    return f"{{ {triple} }} UNION {{ VALUES ({s.text} {o.text}) {{ {pairs} }} FILTER NOT EXISTS {{ {triple} }} }}"


def rewrite_properties(store: GraphStore, sparql: str) -> str:
    """``sparql`` with simple topology-property triple patterns expanded (see module doc)."""
    if "geosparql" not in sparql or not _MENTION.search(sparql):
        return sparql
    toks = list(tokens(sparql))
    if not any(t.kind == "word" and t.text.upper() in ("SELECT", "ASK") for t in toks):
        return sparql  # CONSTRUCT templates and updates are left alone
    prefixes = _prefixes(toks)
    edits: list[tuple[int, int, str]] = []
    objs: _Objects | None = None
    for i in range(2, len(toks) - 2):
        iri = _iri(toks[i], prefixes)
        if iri is None or not iri.startswith(GEO) or iri[len(GEO) :] not in TOPOLOGY:
            continue
        s, p, o = toks[i - 1], toks[i], toks[i + 1]
        before, after = toks[i - 2], toks[i + 2]
        if s.kind not in _TERM or o.kind not in _TERM or before.text not in _BEFORE:
            continue
        if after.text not in _AFTER and after.kind != "word":
            continue
        objs = objs or _objects(geometry_index(store))
        text = _replacement(objs, iri[len(GEO) :], s, p, o, prefixes)
        if text is not None:
            edits.append((s.start, o.start + len(o.text), text))
    for start, end, text in reversed(edits):
        sparql = sparql[:start] + text + sparql[end:]
    return sparql


# The RDFS part of the GeoSPARQL 1.0 ontology that entailment needs (requirements 25-27).
GEOSPARQL_SCHEMA = f"""
@prefix geo: <{GEO}> . @prefix rdfs: <{RDFS}> . @prefix sf: <http://www.opengis.net/ont/sf#> .
geo:Feature rdfs:subClassOf geo:SpatialObject . geo:Geometry rdfs:subClassOf geo:SpatialObject .
geo:hasDefaultGeometry rdfs:subPropertyOf geo:hasGeometry .
geo:hasGeometry rdfs:domain geo:Feature ; rdfs:range geo:Geometry .
geo:asWKT rdfs:subPropertyOf geo:hasSerialization ; rdfs:domain geo:Geometry .
geo:asGML rdfs:subPropertyOf geo:hasSerialization ; rdfs:domain geo:Geometry .
sf:Point rdfs:subClassOf sf:Geometry . sf:Curve rdfs:subClassOf sf:Geometry .
sf:Surface rdfs:subClassOf sf:Geometry . sf:LineString rdfs:subClassOf sf:Curve .
sf:Polygon rdfs:subClassOf sf:Surface . sf:Geometry rdfs:subClassOf geo:Geometry .
"""
_RULES = [
    f"INSERT {{ ?s <{RDF}type> ?d }} WHERE {{ ?s <{RDF}type> ?c . ?c <{RDFS}subClassOf> ?d "
    f"FILTER NOT EXISTS {{ ?s <{RDF}type> ?d }} }}",
    f"INSERT {{ ?s ?q ?o }} WHERE {{ ?s ?p ?o . ?p <{RDFS}subPropertyOf> ?q FILTER NOT EXISTS {{ ?s ?q ?o }} }}",
    f"INSERT {{ ?s <{RDF}type> ?c }} WHERE {{ ?s ?p ?o . ?p <{RDFS}domain> ?c FILTER NOT EXISTS {{ ?s <{RDF}type> ?c }} }}",
    f"INSERT {{ ?o <{RDF}type> ?c }} WHERE {{ ?s ?p ?o . ?p <{RDFS}range> ?c FILTER(!isLiteral(?o)) "
    f"FILTER NOT EXISTS {{ ?o <{RDF}type> ?c }} }}",
]


def rdfs_closure(store: GraphStore, max_rounds: int = 20) -> int:
    """Materialise RDFS subclass/subproperty/domain/range entailments (with the GeoSPARQL
    schema) in the default graph of a store; returns the triples added (each rule inserts only
    triples not yet in any graph, so the count of the union grows by exactly those)."""

    def count() -> int:
        return int(store.select("SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }")[0]["n"].value)

    store.load(GEOSPARQL_SCHEMA.encode(), ox.RdfFormat.TURTLE)
    before = count()
    for _ in range(max_rounds):
        n = count()
        for rule in _RULES:
            store.update(rule)
        if count() == n:
            break
    return count() - before
