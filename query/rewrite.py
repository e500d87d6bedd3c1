"""Index-backed GeoSPARQL query rewriting: spatial FILTERs answered from the STRtree.

A query whose WHERE clause filters a geometry literal variable against a constant geometry,

    ?g geo:asWKT ?w . FILTER(geof:distance(?w, "<crs> POINT (1 2)"^^geo:wktLiteral, uom:metre) < 5)
    ?g geo:asWKT ?w . FILTER(geof:sfIntersects(?w, ?area))      # ?area passed as a binding

gets a ``VALUES ?w { ... }`` block of the literals the index says may match, at the start of
its top-level group. The FILTER stays, so results are exactly those of the plain query; the
store just no longer calls the Python function on every geometry.

The plan is found on rdflib's SPARQL algebra (cached per query text), never by pattern-matching
text: a filter conjunct qualifies only if the literal variable is bound by a triple pattern in
every solution of the pattern it filters (not in an OPTIONAL, UNION branch or sub-select), so
joining with ``VALUES`` can only remove solutions the filter would remove anyway.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import pyoxigraph as ox
from rdflib import Literal as RLiteral
from rdflib import URIRef
from rdflib import Variable as RVariable
from rdflib.plugins.sparql.algebra import translateQuery
from rdflib.plugins.sparql.parser import parseQuery
from rdflib.plugins.sparql.parserutils import CompValue

from bimloc.ontology import GEOF
from bimloc.query.geosparql import units
from bimloc.query.geosparql.functions import RELATIONS
from bimloc.query.geosparql.wkt import Geo, parse_term
from bimloc.query.index import GeometryIndex, geometry_index
from bimloc.query.sparqltext import tokens
from bimloc.query.store import GraphStore

# Every relation but the disjoint ones implies that the two geometries intersect.
INTERSECTING = frozenset(
    r for r in (*RELATIONS, "sfOverlaps", "sfCrosses") if r not in ("sfDisjoint", "ehDisjoint", "rcc8dc")
)
# Algebra nodes whose solutions keep their operand's bindings: constraints are collected along
# them. The solution modifiers at the root are stripped first (a sub-select's Project is not
# on the spine: its variables are scoped).
_SPINE = {"Filter", "Extend", "Join", "LeftJoin", "Minus", "Graph"}
_ROOT = {"Project", "Distinct", "Reduced", "Slice", "OrderBy"}


@dataclass(frozen=True, slots=True)
class Constraint:
    """``var`` (a geometry literal variable) must satisfy ``kind`` with a constant geometry:
    ``intersects``, or ``dwithin`` ``radius`` ``unit``. Constants are a literal's lexical
    form + datatype, or the name of a bound variable."""

    var: str
    kind: str
    const: tuple[str, str] | str
    radius: float | str | None = None
    unit: str | None = None


def _certain(p: object) -> set[str]:
    """Variables bound in every solution of algebra node ``p`` (by a triple pattern)."""
    if not isinstance(p, CompValue):
        return set()
    if p.name == "BGP":
        return {str(t) for tr in p["triples"] for t in (tr[0], tr[2]) if isinstance(t, RVariable)}
    if p.name == "Join":
        return _certain(p["p1"]) | _certain(p["p2"])
    if p.name in ("LeftJoin", "Minus"):
        return _certain(p["p1"])
    if p.name == "Union":
        return _certain(p["p1"]) & _certain(p["p2"])
    if p.name in ("Filter", "Extend", "Graph", "Distinct", "Reduced", "OrderBy", "Slice"):
        return _certain(p["p"])
    return set()


def _conjuncts(e: object) -> list[object]:
    if isinstance(e, CompValue) and e.name == "ConditionalAndExpression":
        out = _conjuncts(e["expr"])
        for o in e.get("other") or []:
            out += _conjuncts(o)
        return out
    return [e]


def _const(t: object) -> tuple[str, str] | str | None:
    if isinstance(t, RLiteral) and t.datatype is not None:
        return (str(t), str(t.datatype))
    if isinstance(t, RVariable):
        return str(t)
    return None


def _relation_constraint(e: CompValue, certain: set[str]) -> Constraint | None:
    name = str(e["iri"]).removeprefix(GEOF)
    args = list(e.get("expr") or [])
    if not str(e["iri"]).startswith(GEOF) or name not in INTERSECTING or len(args) != 2:
        return None
    for var, other in ((args[0], args[1]), (args[1], args[0])):
        if isinstance(var, RVariable) and str(var) in certain:
            c = _const(other)
            if c is not None and c != str(var) and not (isinstance(c, str) and c in certain):
                return Constraint(str(var), "intersects", c)
    return None


def _distance_constraint(e: CompValue, certain: set[str]) -> Constraint | None:
    op, left, right = e.get("op"), e.get("expr"), e.get("other")
    if op in (">", ">="):
        left, right, op = right, left, "<"
    if op not in ("<", "<=") or not (isinstance(left, CompValue) and left.name == "Function"):
        return None
    if str(left["iri"]) != GEOF + "distance" or len(left.get("expr") or []) != 3:
        return None
    a, b, unit = left["expr"]
    if not isinstance(unit, URIRef):
        return None
    radius: float | str
    if isinstance(right, RLiteral):
        try:
            radius = float(right)
        except (TypeError, ValueError):
            return None
    elif isinstance(right, RVariable):
        radius = str(right)
    else:
        return None
    rel = _relation_constraint(CompValue("Function", iri=URIRef(GEOF + "sfIntersects"), expr=[a, b]), certain)
    return None if rel is None else Constraint(rel.var, "dwithin", rel.const, radius, str(unit))


_DETECT = {"Function": _relation_constraint, "RelationalExpression": _distance_constraint}


def _plan_node(p: object, out: list[Constraint]) -> None:
    if not isinstance(p, CompValue) or p.name not in _SPINE:
        return
    if p.name == "Filter":
        certain = _certain(p["p"])
        for c in _conjuncts(p["expr"]):
            detect = _DETECT.get(c.name) if isinstance(c, CompValue) else None
            hit = detect(c, certain) if detect else None
            if hit is not None:
                out.append(hit)
    for key in ("p", "p1") if p.name != "Join" else ("p1", "p2"):
        _plan_node(p.get(key), out)


@lru_cache(maxsize=512)
def plan(sparql: str) -> tuple[Constraint, ...]:
    """The index constraints of a query (empty when it has none or rdflib cannot read it)."""
    if "geosparql" not in sparql:  # no GeoSPARQL namespace: nothing to plan (the robot's path)
        return ()
    try:
        q = translateQuery(parseQuery(sparql))
    except Exception:  # rdflib's parser is stricter than pyoxigraph in places: no rewrite then
        return ()
    if q.algebra.name not in ("SelectQuery", "AskQuery", "ConstructQuery", "DescribeQuery"):
        return ()
    out: list[Constraint] = []
    root = q.algebra["p"]
    while isinstance(root, CompValue) and root.name in _ROOT:
        root = root["p"]
    _plan_node(root, out)
    return tuple(out)


def _geometry(c: tuple[str, str] | str, bindings: Mapping[str, object]) -> Geo | None:
    if isinstance(c, str):
        return parse_term(bindings.get(c))
    return parse_term(ox.Literal(c[0], datatype=ox.NamedNode(c[1])))


def _radius(c: Constraint, g: Geo, bindings: Mapping[str, object]) -> float | None:
    """The search radius in the CRS's own units, or None where no exact bound is known."""
    r = c.radius
    if isinstance(r, str):
        t = bindings.get(r)
        try:
            r = float(t.value) if isinstance(t, ox.Literal) else None
        except ValueError:
            r = None
    if r is None or not math.isfinite(r):
        return None
    if not g.geographic and c.unit in units.LINEAR:
        return r * units.LINEAR[c.unit]
    if g.geographic and c.unit in units.ANGULAR:
        return r * units.ANGULAR[c.unit]
    return None  # metres on a geographic CRS: no planar bound in degrees without a projection


def candidates(
    index: GeometryIndex, c: Constraint, bindings: Mapping[str, object]
) -> list[ox.Literal] | None:
    """Literals that may satisfy ``c``; None when the index cannot bound it (no rewrite)."""
    g = _geometry(c.const, bindings)
    if g is None or g.geom.is_empty:
        return None
    if c.kind == "dwithin":
        r = _radius(c, g, bindings)
        if r is None:
            return None
        idx = index.candidates(g.geom, g.frame, "dwithin", max(r, 0.0))
    else:
        idx = index.candidates(g.geom, g.frame, "intersects")
    return [index.literals[i] for i in idx]


def top_group(sparql: str) -> int | None:
    """Offset just inside the ``{`` of the query's WHERE group (a CONSTRUCT template, and
    braces inside the SELECT clause's parentheses, are skipped)."""
    depth = parens = 0
    form = None
    skip_template = False
    for t in tokens(sparql):
        word = t.text.upper() if t.kind == "word" else ""
        if form is None and word in ("SELECT", "ASK", "CONSTRUCT", "DESCRIBE"):
            form = word
            skip_template = word == "CONSTRUCT"
            continue
        if form == "CONSTRUCT" and word == "WHERE" and depth == 0:
            skip_template = False
        if t.text == "(":
            parens += 1
        elif t.text == ")":
            parens -= 1
        elif t.text == "{":
            if depth == 0 and parens == 0 and form is not None and not skip_template:
                return t.start + 1
            depth += 1
        elif t.text == "}":
            depth -= 1
    return None


def rewrite(store: GraphStore, sparql: str, bindings: Mapping[str, object] | None = None) -> str:
    """``sparql`` with ``VALUES`` blocks from the spatial index (unchanged when none applies)."""
    cs = plan(sparql)
    if not cs:
        return sparql
    b = {k.lstrip("?$"): v for k, v in (bindings or {}).items()}
    blocks = []
    index = geometry_index(store)
    for c in cs:
        if c.var in b:
            continue
        lits = candidates(index, c, b)
        if lits is not None:
            blocks.append(f"VALUES ?{c.var} {{ {' '.join(str(x) for x in lits)} }}")
    at = top_group(sparql) if blocks else None
    if at is None:
        return sparql
    return sparql[:at] + " " + " ".join(blocks) + " " + sparql[at:]
