"""The GeoSPARQL 1.1 functions on one geometry: ``geof:area``, ``length``, ``centroid``,
``geometryType``, ``asGeoJSON`` and ``transform`` (pyproj for CRS changes and for measures on
the ellipsoid).

Measures follow the frame: on a geographic CRS (CRS84, EPSG:4326) area and length are geodesic
on WGS84; on any other CRS they are Cartesian in its units, which for bimloc's storey frames
(local engineering CRSs) and for projected EPSG CRSs are metres. GeoJSON (RFC 7946) is always
WGS84 longitude/latitude, so ``asGeoJSON`` transforms to CRS84 first and is unbound for a frame
pyproj does not know (a storey's local CRS: put it on the earth with ``bimloc export --format
geojson``, which reads the model's map conversion).
"""

from __future__ import annotations

import json
import re
from functools import lru_cache
from typing import TYPE_CHECKING

import pyoxigraph as ox
import shapely
from shapely.geometry.base import BaseGeometry

from bimloc.ontology import GEO, UOM, XSD
from bimloc.query.georef import transform_points
from bimloc.query.geosparql import units
from bimloc.query.geosparql.wkt import CRS84, Geo, parse_term, to_term

if TYPE_CHECKING:
    from pyproj import Transformer

GEOJSON_LITERAL = GEO + "geoJSONLiteral"
SF = "http://www.opengis.net/ont/sf#"
_EPSG = re.compile(r"^(?:https?://www\.opengis\.net/def/crs/EPSG/0/|urn:ogc:def:crs:EPSG::|EPSG:)(\d+)$")
# square metres per unit; a linear unit means its square
AREA = {
    UOM + "squareMetre": 1.0,
    UOM + "squareMeter": 1.0,
    UOM + "squareKilometre": 1e6,
    UOM + "squareKilometer": 1e6,
    UOM + "hectare": 1e4,
    UOM + "squareFoot": 0.3048**2,
    **{u: f * f for u, f in units.LINEAR.items()},
}


def pyproj_name(crs: str) -> str | None:
    """The pyproj name of a CRS IRI (EPSG codes and CRS84), or None for one it cannot know."""
    if crs in (CRS84, "urn:ogc:def:crs:OGC:1.3:CRS84"):
        return "OGC:CRS84"
    m = _EPSG.match(crs)
    return f"EPSG:{m.group(1)}" if m else None


@lru_cache(maxsize=64)
def _transformer(source: str, target: str) -> Transformer | None:
    from pyproj import Transformer
    from pyproj.exceptions import CRSError

    try:  # always_xy: bimloc keeps every geometry in easting/northing (longitude/latitude) order
        return Transformer.from_crs(source, target, always_xy=True)
    except CRSError:
        return None


def reproject(g: Geo, target_iri: str) -> BaseGeometry | None:
    """``g``'s geometry in the CRS ``target_iri`` (axis order as bimloc keeps it), or None."""
    if g.frame == Geo(g.geom, target_iri, g.datatype).frame:  # the same frame, axis order aside
        return g.geom
    source, target = pyproj_name(g.crs), pyproj_name(target_iri)
    t = _transformer(source, target) if source and target else None
    if t is None:
        return None
    return shapely.transform(g.geom, lambda xy: transform_points(t, xy))


@lru_cache(maxsize=1)
def _geod():
    from pyproj import Geod

    return Geod(ellps="WGS84")


def _unit(unit: object, table: dict[str, float]) -> float | None:
    u = unit.value if isinstance(unit, ox.NamedNode) else units.METRE
    return table.get(u)


def _double(v: float) -> ox.Literal:
    return ox.Literal(repr(float(v)), datatype=ox.NamedNode(XSD + "double"))


def area(a: object, unit: object = None) -> ox.Literal | None:
    """The area of a surface in ``unit`` (a ``uom:`` IRI; default m²), geodesic on a geographic
    CRS; unbound for an unknown unit or geometry."""
    g, per = parse_term(a), _unit(unit, AREA)
    if g is None or per is None:
        return None
    m2 = abs(_geod().geometry_area_perimeter(g.geom)[0]) if g.geographic else g.geom.area
    return _double(m2 / per)


def length(a: object, unit: object = None) -> ox.Literal | None:
    """The length of a curve, the perimeter of a surface (GeoSPARQL 1.1), 0 for points."""
    g, per = parse_term(a), _unit(unit, units.LINEAR)
    if g is None or per is None:
        return None
    m = _geod().geometry_length(g.geom) if g.geographic else g.geom.length
    return _double(m / per)


def centroid(a: object) -> ox.Literal | None:
    """The centroid, in the geometry's own CRS and literal type."""
    g = parse_term(a)
    return None if g is None else to_term(g.geom.centroid, g.crs, g.datatype)


def geometry_type(a: object) -> ox.Literal | None:
    """The Simple Features class of the geometry as an ``xsd:anyURI`` (``sf:Polygon``...)."""
    g = parse_term(a)
    return None if g is None else ox.Literal(SF + g.geom.geom_type, datatype=ox.NamedNode(XSD + "anyURI"))


def as_geojson(a: object) -> ox.Literal | None:
    """The geometry as a GeoJSON literal in WGS84 (RFC 7946); unbound where its CRS is unknown."""
    g = parse_term(a)
    if g is None:
        return None
    wgs84 = reproject(g, CRS84)
    if wgs84 is None:
        return None
    text = json.dumps(shapely.geometry.mapping(wgs84), separators=(",", ":"))
    return ox.Literal(text, datatype=ox.NamedNode(GEOJSON_LITERAL))


def transform(a: object, crs: object) -> ox.Literal | None:
    """The geometry in the CRS named by ``crs`` (an IRI or an ``xsd:anyURI`` literal)."""
    g = parse_term(a)
    target = crs.value if isinstance(crs, ox.NamedNode | ox.Literal) else None
    if g is None or not target:
        return None
    out = reproject(g, target)
    return None if out is None else to_term(out, target, g.datatype)


TABLE = {
    "area": area,
    "length": length,
    "centroid": centroid,
    "geometryType": geometry_type,
    "asGeoJSON": as_geojson,
    "transform": transform,
}
