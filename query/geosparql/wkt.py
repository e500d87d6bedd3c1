"""Geometry literals <-> shapely: ``geo:wktLiteral`` (with its optional ``<CRS IRI>`` prefix) and
``geo:gmlLiteral`` (GML 3 simple features), parsed once and cached by lexical form.

Geometries are compared in one axis order: EPSG:4326 declares latitude first, so its
coordinates are swapped to CRS84's longitude/latitude when parsed; the CRS is kept beside the
geometry so that functions can refuse to mix unrelated frames.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache

import pyoxigraph as ox
import shapely
from shapely.geometry.base import BaseGeometry

from bimloc.ontology import GEO

CRS84 = "http://www.opengis.net/def/crs/OGC/1.3/CRS84"
EPSG4326 = "http://www.opengis.net/def/crs/EPSG/0/4326"
WKT_LITERAL = GEO + "wktLiteral"
GML_LITERAL = GEO + "gmlLiteral"
GML_NS = "http://www.opengis.net/ont/gml"
LAT_FIRST = frozenset({EPSG4326, "urn:ogc:def:crs:EPSG::4326", "EPSG:4326"})
GEOGRAPHIC = frozenset({CRS84, "urn:ogc:def:crs:OGC:1.3:CRS84", *LAT_FIRST})


@dataclass(frozen=True, slots=True)
class Geo:
    """A parsed literal: geometry in the CRS's easting/northing (or lon/lat) order, its CRS IRI
    and the literal datatype it came from (results keep the caller's serialisation)."""

    geom: BaseGeometry
    crs: str
    datatype: str

    @property
    def geographic(self) -> bool:
        return self.crs in GEOGRAPHIC

    @property
    def frame(self) -> str:
        """Frames that differ only by axis order compare equal (both are normalised to CRS84)."""
        return CRS84 if self.geographic else self.crs


def _swap(g: BaseGeometry) -> BaseGeometry:
    return shapely.transform(g, lambda c: c[:, ::-1])


@lru_cache(maxsize=200_000)
def parse_wkt(lexical: str) -> Geo:
    """A wktLiteral lexical form; raises ValueError on malformed text."""
    s = lexical.strip()
    crs = CRS84
    if s.startswith("<"):
        end = s.find(">")
        if end < 0:
            raise ValueError(f"unterminated CRS IRI in wktLiteral: {lexical[:60]!r}")
        crs, s = s[1:end], s[end + 1 :].strip()
    g = shapely.from_wkt(s) if s else shapely.GeometryCollection()
    if crs in LAT_FIRST:
        g = _swap(g)
    return Geo(g, crs, WKT_LITERAL)


def _coords(el: ET.Element) -> list[tuple[float, ...]]:
    pts: list[tuple[float, ...]] = []
    for child in el.iter():
        tag = child.tag.rsplit("}", 1)[-1]
        text = (child.text or "").strip()
        if tag in ("posList", "pos") and text:
            dim = int(child.get("srsDimension", "2"))
            vals = [float(v) for v in text.split()]
            pts.extend(tuple(vals[i : i + dim]) for i in range(0, len(vals), dim))
        elif tag == "coordinates" and text:
            pts.extend(tuple(float(v) for v in t.split(",")) for t in text.split())
    return pts


def _gml(el: ET.Element) -> BaseGeometry:
    tag = el.tag.rsplit("}", 1)[-1]
    kids = [c for c in el if isinstance(c.tag, str)]
    if tag == "Point":
        pts = _coords(el)
        return shapely.Point(pts[0]) if pts else shapely.Point()
    if tag in ("LineString", "LinearRing", "Curve"):
        pts = _coords(el)
        return shapely.LineString(pts) if pts else shapely.LineString()
    if tag in ("Polygon", "Surface"):
        shell, holes = None, []
        for c in el.iter():
            ctag = c.tag.rsplit("}", 1)[-1]
            if ctag in ("exterior", "outerBoundaryIs"):
                shell = _coords(c)
            elif ctag in ("interior", "innerBoundaryIs"):
                holes.append(_coords(c))
        return shapely.Polygon(shell, holes) if shell else shapely.Polygon()
    if tag == "Envelope":
        lo = [float(v) for v in (el.findtext(f"{{{GML_NS}}}lowerCorner") or "").split()]
        hi = [float(v) for v in (el.findtext(f"{{{GML_NS}}}upperCorner") or "").split()]
        return shapely.box(lo[0], lo[1], hi[0], hi[1])
    if tag.startswith("Multi") or tag in ("MultiGeometry", "CompositeCurve", "CompositeSurface"):
        parts = [_gml(m) for member in kids for m in member if isinstance(m.tag, str)]
        cls = {
            "MultiPoint": shapely.MultiPoint,
            "MultiCurve": shapely.MultiLineString,
            "MultiLineString": shapely.MultiLineString,
            "MultiSurface": shapely.MultiPolygon,
            "MultiPolygon": shapely.MultiPolygon,
        }.get(tag, shapely.GeometryCollection)
        return cls(parts)
    raise ValueError(f"unsupported GML geometry <{tag}>")


@lru_cache(maxsize=50_000)
def parse_gml(lexical: str) -> Geo:
    """A gmlLiteral (one GML geometry element); the CRS comes from its ``srsName``."""
    if not lexical.strip():  # GeoSPARQL 1.1: an empty literal is the empty geometry
        return Geo(shapely.GeometryCollection(), CRS84, GML_LITERAL)
    try:
        root = ET.fromstring(lexical.strip())
    except ET.ParseError as exc:
        raise ValueError(f"malformed gmlLiteral: {exc}") from None
    crs = root.get("srsName") or CRS84
    g = _gml(root)
    if crs in LAT_FIRST:
        g = _swap(g)
    return Geo(g, crs, GML_LITERAL)


def parse_term(term: object) -> Geo | None:
    """A geometry literal term, or None for anything else (GeoSPARQL functions then yield an
    error, i.e. an unbound result)."""
    if not isinstance(term, ox.Literal):
        return None
    dt = term.datatype.value
    try:
        if dt == WKT_LITERAL:
            return parse_wkt(term.value)
        if dt == GML_LITERAL:
            return parse_gml(term.value)
    except (ValueError, shapely.errors.GEOSException, IndexError):
        return None
    return None


def _gml_text(g: BaseGeometry) -> str:
    def pos(coords) -> str:
        return " ".join(f"{c:.12g}" for xy in coords for c in xy[:2])

    t = g.geom_type
    if g.is_empty:
        return f"<gml:{t}/>" if t != "GeometryCollection" else "<gml:MultiGeometry/>"
    if t == "Point":
        return f"<gml:Point><gml:pos>{pos(g.coords)}</gml:pos></gml:Point>"
    if t == "LineString":
        return f"<gml:LineString><gml:posList>{pos(g.coords)}</gml:posList></gml:LineString>"
    if t == "Polygon":

        def ring(tag: str, r) -> str:
            return f"<gml:{tag}><gml:LinearRing><gml:posList>{pos(r.coords)}</gml:posList></gml:LinearRing></gml:{tag}>"

        inner = "".join(ring("interior", r) for r in g.interiors)
        return f"<gml:Polygon>{ring('exterior', g.exterior)}{inner}</gml:Polygon>"
    member = {"MultiPoint": "pointMember", "MultiLineString": "curveMember", "MultiPolygon": "surfaceMember"}
    outer = {"MultiPoint": "MultiPoint", "MultiLineString": "MultiCurve", "MultiPolygon": "MultiSurface"}
    m = member.get(t, "geometryMember")
    body = "".join(f"<gml:{m}>{_gml_text(p)}</gml:{m}>" for p in g.geoms)
    return f"<gml:{outer.get(t, 'MultiGeometry')}>{body}</gml:{outer.get(t, 'MultiGeometry')}>"


def to_term(g: BaseGeometry, crs: str, datatype: str = WKT_LITERAL) -> ox.Literal:
    """A result geometry as a literal of the caller's datatype, in the caller's CRS axis order."""
    if crs in LAT_FIRST:
        g = _swap(g)
    if datatype == GML_LITERAL:
        text = _gml_text(g)
        head, rest = text.split(">", 1) if not text.endswith("/>") else (text[:-2], "/>")
        attrs = f' xmlns:gml="{GML_NS}" srsName="{crs}"'
        text = f"{head}{attrs}>{rest}" if rest != "/>" else f"{head}{attrs}/>"
        return ox.Literal(text, datatype=ox.NamedNode(GML_LITERAL))
    body = shapely.to_wkt(g, rounding_precision=-1, trim=True)
    lexical = body if crs == CRS84 else f"<{crs}> {body}"
    return ox.Literal(lexical, datatype=ox.NamedNode(WKT_LITERAL))
