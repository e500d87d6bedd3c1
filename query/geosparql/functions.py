"""GeoSPARQL 1.0/1.1 filter functions (``geof:``) as pyoxigraph custom functions over shapely 2.

Each function takes RDF terms and returns a term, or None for a GeoSPARQL error (bad literal,
unknown unit, geometries in unrelated CRSs): SPARQL then leaves the value unbound, as an
expression error should. Parsed geometries are cached by lexical form (see :mod:`.wkt`).
"""

from __future__ import annotations

from collections.abc import Callable

import pyoxigraph as ox
import shapely
from shapely.geometry.base import BaseGeometry

from bimloc.ontology import GEOF, XSD
from bimloc.query.geosparql import measures, units
from bimloc.query.geosparql.wkt import GML_LITERAL, WKT_LITERAL, Geo, parse_term, to_term

Fn = Callable[..., ox.Literal | ox.NamedNode | None]
_TRUE = ox.Literal("true", datatype=ox.NamedNode(XSD + "boolean"))
_FALSE = ox.Literal("false", datatype=ox.NamedNode(XSD + "boolean"))

# DE-9IM patterns of GeoSPARQL 1.0, tables 5-7 (a relation holds if any of its patterns matches)
SIMPLE_FEATURES = {
    "sfEquals": ("TFFFTFFFT",),
    "sfDisjoint": ("FF*FF****",),
    "sfIntersects": ("T********", "*T*******", "***T*****", "****T****"),
    "sfTouches": ("FT*******", "F**T*****", "F***T****"),
    "sfWithin": ("T*F**F***",),
    "sfContains": ("T*****FF*",),
}
EGENHOFER = {
    "ehEquals": ("TFFFTFFFT",),
    "ehDisjoint": ("FF*FF****",),
    "ehMeet": ("FT*******", "F**T*****", "F***T****"),
    "ehOverlap": ("T*T***T**",),
    "ehCovers": ("T*TFT*FF*",),
    "ehCoveredBy": ("TFF*TFT**",),
    "ehInside": ("TFF*FFT**",),
    "ehContains": ("T*TFF*FF*",),
}
RCC8 = {
    "rcc8eq": ("TFFFTFFFT",),
    "rcc8dc": ("FFTFFTTTT",),
    "rcc8ec": ("FFTFTTTTT",),
    "rcc8po": ("TTTTTTTTT",),
    "rcc8tppi": ("TTTFTTFFT",),
    "rcc8tpp": ("TFFTTFTTT",),
    "rcc8ntpp": ("TFFTFFTTT",),
    "rcc8ntppi": ("TTTFFTFFT",),
}
RELATIONS = {**SIMPLE_FEATURES, **EGENHOFER, **RCC8}
# sfOverlaps / sfCrosses depend on the dimensions of the two geometries: shapely implements the
# OGC definitions exactly, so they are predicates rather than patterns.
PREDICATES: dict[str, Callable[[BaseGeometry, BaseGeometry], bool]] = {
    "sfOverlaps": shapely.overlaps,
    "sfCrosses": shapely.crosses,
    "sfEquals": lambda a, b: (a.is_empty and b.is_empty) or bool(shapely.equals(a, b)),
}
# Egenhofer's and RCC8's equality patterns are written for regions (their boundary-boundary
# cell fails for points): equality is topological equality for every geometry type.
PREDICATES["ehEquals"] = PREDICATES["rcc8eq"] = PREDICATES["sfEquals"]


def boolean(v: bool) -> ox.Literal:
    return _TRUE if v else _FALSE


def double(v: float) -> ox.Literal:
    return ox.Literal(repr(float(v)), datatype=ox.NamedNode(XSD + "double"))


def _pair(a: object, b: object) -> tuple[Geo, Geo] | None:
    ga, gb = parse_term(a), parse_term(b)
    if ga is None or gb is None or ga.frame != gb.frame:
        return None
    return ga, gb


def holds(name: str, a: BaseGeometry, b: BaseGeometry) -> bool:
    """Whether topological relation ``name`` (``sfWithin``, ``ehMeet``, ``rcc8po``...) holds."""
    pred = PREDICATES.get(name)
    if pred is not None:
        return bool(pred(a, b))
    if a.is_empty or b.is_empty:  # only disjointness can hold with an empty geometry
        return name in ("sfDisjoint", "ehDisjoint", "rcc8dc")
    return any(shapely.relate_pattern(a, b, p) for p in RELATIONS[name])


def _relation(name: str) -> Fn:
    def fn(a: object, b: object) -> ox.Literal | None:
        p = _pair(a, b)
        return None if p is None else boolean(holds(name, p[0].geom, p[1].geom))

    fn.__name__ = name
    return fn


def _number(t: object) -> float | None:
    if not isinstance(t, ox.Literal):
        return None
    try:
        return float(t.value)
    except ValueError:
        return None


def distance(a: object, b: object, unit: object = None) -> ox.Literal | None:
    """``geof:distance`` in ``unit`` (metres by default); on the ellipsoid for geographic CRSs."""
    p = _pair(a, b)
    if p is None or p[0].geom.is_empty or p[1].geom.is_empty:
        return None
    ga, gb = p
    u = unit.value if isinstance(unit, ox.NamedNode) else units.METRE
    if ga.geographic:
        if u in units.LINEAR:
            return double(units.geographic_distance_m(ga.geom, gb.geom) / units.LINEAR[u])
        if u in units.ANGULAR:
            return double(ga.geom.distance(gb.geom) / units.ANGULAR[u])
        return None
    # a projected or local engineering CRS: coordinates are metres (bimloc's storey frames)
    return double(ga.geom.distance(gb.geom) / units.LINEAR[u]) if u in units.LINEAR else None


def buffer(a: object, radius: object, unit: object = None) -> ox.Literal | None:
    """``geof:buffer`` by ``radius`` in ``unit`` (metres by default; metric also for geographic CRSs)."""
    g, r = parse_term(a), _number(radius)
    if g is None or r is None:
        return None
    u = unit.value if isinstance(unit, ox.NamedNode) else units.METRE
    if u in units.LINEAR:
        m = r * units.LINEAR[u]
        out = units.metric_buffer_geographic(g.geom, m) if g.geographic else g.geom.buffer(m)
    elif u in units.ANGULAR and g.geographic:
        out = g.geom.buffer(r * units.ANGULAR[u])
    else:
        return None
    return to_term(out, g.crs, g.datatype)


def _unary(op: Callable[[BaseGeometry], BaseGeometry]) -> Fn:
    def fn(a: object) -> ox.Literal | None:
        g = parse_term(a)
        return None if g is None else to_term(op(g.geom), g.crs, g.datatype)

    return fn


def _binary(op: Callable[[BaseGeometry, BaseGeometry], BaseGeometry]) -> Fn:
    def fn(a: object, b: object) -> ox.Literal | None:
        p = _pair(a, b)
        return None if p is None else to_term(op(p[0].geom, p[1].geom), p[0].crs, p[0].datatype)

    return fn


def relate(a: object, b: object, pattern: object) -> ox.Literal | None:
    """``geof:relate``: whether the DE-9IM matrix of the two geometries matches ``pattern``."""
    p = _pair(a, b)
    if p is None or not isinstance(pattern, ox.Literal) or len(pattern.value) != 9:
        return None
    return boolean(shapely.relate_pattern(p[0].geom, p[1].geom, pattern.value.upper()))


def get_srid(a: object) -> ox.Literal | None:
    """``geof:getSRID``: the geometry's CRS IRI."""
    g = parse_term(a)  # GeoSPARQL 1.0: the CRS IRI as an xsd:anyURI
    return None if g is None else ox.Literal(g.crs, datatype=ox.NamedNode(XSD + "anyURI"))


def _measure(op: Callable[[Geo], float | int | bool]) -> Fn:
    def fn(a: object) -> ox.Literal | None:
        g = parse_term(a)
        if g is None:
            return None
        v = op(g)
        if isinstance(v, bool):
            return boolean(v)
        if isinstance(v, int):
            return ox.Literal(str(v), datatype=ox.NamedNode(XSD + "integer"))
        return double(v)

    return fn


def _dimension(g: Geo) -> int:
    return max(int(shapely.get_dimensions(g.geom)), 0)


def _serialise(datatype: str) -> Fn:
    def fn(a: object) -> ox.Literal | None:
        g = parse_term(a)
        return None if g is None else to_term(g.geom, g.crs, datatype)

    return fn


def functions() -> dict[ox.NamedNode, Fn]:
    """Every ``geof:`` function bimloc implements, keyed by IRI (pyoxigraph's custom_functions)."""
    table: dict[str, Fn] = {name: _relation(name) for name in {*RELATIONS, *PREDICATES}}
    table |= {
        "distance": distance,
        "buffer": buffer,
        "relate": relate,
        "getSRID": get_srid,
        "envelope": _unary(lambda g: g.envelope),
        "convexHull": _unary(lambda g: g.convex_hull),
        "boundary": _unary(lambda g: g.boundary),
        "intersection": _binary(shapely.intersection),
        "union": _binary(shapely.union),
        "difference": _binary(shapely.difference),
        "symDifference": _binary(shapely.symmetric_difference),
        "isEmpty": _measure(lambda g: bool(g.geom.is_empty)),
        "isSimple": _measure(lambda g: bool(g.geom.is_simple)),
        "dimension": _measure(_dimension),
        "coordinateDimension": _measure(lambda g: int(shapely.get_coordinate_dimension(g.geom))),
        "spatialDimension": _measure(lambda g: int(shapely.get_coordinate_dimension(g.geom))),
        "numGeometries": _measure(lambda g: int(shapely.get_num_geometries(g.geom))),
        "minX": _measure(lambda g: float(g.geom.bounds[0])),
        "minY": _measure(lambda g: float(g.geom.bounds[1])),
        "maxX": _measure(lambda g: float(g.geom.bounds[2])),
        "maxY": _measure(lambda g: float(g.geom.bounds[3])),
        "asWKT": _serialise(WKT_LITERAL),
        "asGML": _serialise(GML_LITERAL),
    }
    table |= measures.TABLE
    table["metricDistance"] = lambda a, b: distance(a, b, ox.NamedNode(units.METRE))
    table["metricBuffer"] = lambda a, r: buffer(a, r, ox.NamedNode(units.METRE))
    return {ox.NamedNode(GEOF + k): _safe(v) for k, v in table.items()}


def _safe(fn: Fn) -> Fn:
    """A GEOS or parse failure is a SPARQL expression error (unbound), never a crashed query."""

    def wrapped(*args: object) -> ox.Literal | ox.NamedNode | None:
        try:
            return fn(*args)
        except (ValueError, TypeError, shapely.errors.GEOSException, ZeroDivisionError):
            return None

    wrapped.__name__ = getattr(fn, "__name__", "geof")
    return wrapped
