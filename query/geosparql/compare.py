"""Comparing SPARQL results with expected answers (SPARQL XML ``.srx``) as sets of solutions.

Used by the GeoSPARQL compliance runner and its tests. Equality is by value, not by spelling:
numbers within a relative tolerance (expected answers print six significant digits), booleans
``1``/``true`` alike, and geometry literals equal as geometries whatever their serialisation
(WKT or GML, with or without the default CRS prefix).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

import pyoxigraph as ox
import shapely

from bimloc.ontology import XSD
from bimloc.query.geosparql.wkt import GML_LITERAL, WKT_LITERAL, parse_term

SRX = "{http://www.w3.org/2005/sparql-results#}"
NUMERIC = {XSD + t for t in ("double", "float", "decimal", "integer", "int", "long", "nonNegativeInteger")}
GEOMETRY = {WKT_LITERAL, GML_LITERAL}
Solution = dict[str, ox.NamedNode | ox.Literal | ox.BlankNode]


def read_srx(path: str | Path) -> tuple[list[str], list[Solution] | bool]:
    """(variables, solutions or boolean) from a SPARQL Query Results XML file."""
    root = ET.parse(path).getroot()
    variables = [v.get("name", "") for v in root.iter(f"{SRX}variable")]
    boolean = root.find(f"{SRX}boolean")
    if boolean is not None:
        return variables, (boolean.text or "").strip() == "true"
    out: list[Solution] = []
    for res in root.iter(f"{SRX}result"):
        sol: Solution = {}
        for b in res.findall(f"{SRX}binding"):
            sol[b.get("name", "")] = _term(b[0])
        out.append(sol)
    return variables, out


def _term(el: ET.Element) -> ox.NamedNode | ox.Literal | ox.BlankNode:
    tag = el.tag.removeprefix(SRX)
    text = el.text or ""
    if tag == "uri":
        return ox.NamedNode(text.strip())
    if tag == "bnode":
        return ox.BlankNode()
    dt = el.get("datatype")
    lang = el.get("{http://www.w3.org/XML/1998/namespace}lang")
    if lang:
        return ox.Literal(text, language=lang)
    return ox.Literal(text, datatype=ox.NamedNode(dt)) if dt else ox.Literal(text)


def _number(t: ox.Literal) -> float | None:
    if t.datatype.value not in NUMERIC:
        return None
    try:
        return float(t.value)
    except ValueError:
        return None


def same_geometry(a: ox.Literal, b: ox.Literal) -> bool:
    """Whether two WKT literals hold the same geometry in the same frame, allowing for another
    engine's rounding of constructed arcs."""
    ga, gb = parse_term(a), parse_term(b)
    if ga is None or gb is None or ga.frame != gb.frame:
        return False
    if ga.geom.is_empty or gb.geom.is_empty:
        return ga.geom.is_empty and gb.geom.is_empty
    if shapely.equals(ga.geom, gb.geom):
        return True
    # the same construction by another engine (a buffer's arcs): equal to a tiny tolerance
    size = max(ga.geom.length, gb.geom.length, 1e-12)
    return shapely.hausdorff_distance(ga.geom, gb.geom) <= 1e-6 * size


def same_term(a: object, b: object, rel_tol: float = 1e-4) -> bool:
    """Value equality of two RDF terms, lenient where serialisations legitimately differ."""
    if isinstance(a, ox.BlankNode) and isinstance(b, ox.BlankNode):
        return True
    if isinstance(a, ox.Literal) and isinstance(b, ox.Literal):
        da, db = a.datatype.value, b.datatype.value
        if da in GEOMETRY and db in GEOMETRY:
            return same_geometry(a, b)
        na, nb = _number(a), _number(b)
        if na is not None and nb is not None:
            return math.isclose(na, nb, rel_tol=rel_tol, abs_tol=1e-9)
        if da == db == XSD + "boolean":
            return (a.value.strip() in ("1", "true")) == (b.value.strip() in ("1", "true"))
        return a.value.strip() == b.value.strip() and da == db and a.language == b.language
    return a == b


def strict_term(a: object, b: object, rel_tol: float = 1e-3) -> bool:
    """Equality as an independent scorer sees it: numbers to ``rel_tol`` relative, every other
    literal by its lexical form with whitespace ignored and the same datatype and language
    (so a geometry must be written as the benchmark writes it, not merely equal to it)."""
    if isinstance(a, ox.BlankNode) and isinstance(b, ox.BlankNode):
        return True
    if isinstance(a, ox.Literal) and isinstance(b, ox.Literal):
        na, nb = _number(a), _number(b)
        if na is not None and nb is not None:
            return math.isclose(na, nb, rel_tol=rel_tol, abs_tol=1e-12)
        squeeze = "".join
        return (
            squeeze(a.value.split()) == squeeze(b.value.split())
            and a.datatype == b.datatype
            and a.language == b.language
        )
    return a == b


def _match(got: Solution, want: Solution, term=same_term) -> bool:
    return got.keys() == want.keys() and all(term(got[k], want[k]) for k in want)


def strict_solutions(got: Iterable[Solution], want: Iterable[Solution]) -> bool:
    """Multiset equality of solutions under :func:`strict_term` (no duplicates folded)."""
    left, want_l = list(got), list(want)
    if len(left) != len(want_l):
        return False
    for w in want_l:
        hit = next((i for i, g in enumerate(left) if _match(g, w, strict_term)), None)
        if hit is None:
            return False
        left.pop(hit)
    return True


def same_solutions(got: Iterable[Solution], want: Iterable[Solution]) -> bool:
    """Set equality of solutions under :func:`same_term` (a greedy one-to-one matching)."""
    got_l, want_l = list(got), list(want)
    if len(got_l) != len(want_l):
        got_l = _dedupe(got_l)
        want_l = _dedupe(want_l)
        if len(got_l) != len(want_l):
            return False
    left = list(got_l)
    for w in want_l:
        hit = next((i for i, g in enumerate(left) if _match(g, w)), None)
        if hit is None:
            return False
        left.pop(hit)
    return True


def _dedupe(sols: list[Solution]) -> list[Solution]:
    out: list[Solution] = []
    for s in sols:
        if not any(_match(s, o) for o in out):
            out.append(s)
    return out
