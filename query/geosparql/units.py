"""Units of measure (OGC ``uom:``) and metric distance on geographic CRSs.

A storey CRS is a local engineering frame in metres, so there ``uom:metre`` is Cartesian. On a
geographic CRS (CRS84, EPSG:4326) metres are measured on the WGS84 ellipsoid between the
nearest points, and metric buffers are built in a local tangent-plane projection; degrees are
the raw coordinate unit there.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry
from shapely.ops import nearest_points

from bimloc.ontology import UOM

METRE = UOM + "metre"
DEGREE = UOM + "degree"
RADIAN = UOM + "radian"
# metres per unit, for the linear units
LINEAR = {
    METRE: 1.0,
    UOM + "meter": 1.0,
    UOM + "kilometre": 1000.0,
    UOM + "kilometer": 1000.0,
    UOM + "centimetre": 0.01,
    UOM + "millimetre": 0.001,
    UOM + "foot": 0.3048,
    UOM + "US-survey-foot": 1200 / 3937,
}
ANGULAR = {DEGREE: 1.0, RADIAN: 180.0 / math.pi}  # degrees per unit
_A, _F = 6378137.0, 1 / 298.257223563  # WGS84
_R = 6371008.8  # mean Earth radius, for the tangent-plane buffer


def geodesic_m(lon1: float, lat1: float, lon2: float, lat2: float) -> float:
    """Vincenty's inverse formula on WGS84 (mm accuracy); falls back to the sphere near antipodes."""
    if lon1 == lon2 and lat1 == lat2:
        return 0.0
    b = _A * (1 - _F)
    L = math.radians(lon2 - lon1)
    U1, U2 = (
        math.atan((1 - _F) * math.tan(math.radians(lat1))),
        math.atan((1 - _F) * math.tan(math.radians(lat2))),
    )
    sU1, cU1, sU2, cU2 = math.sin(U1), math.cos(U1), math.sin(U2), math.cos(U2)
    lam = L
    for _ in range(200):
        sl, cl = math.sin(lam), math.cos(lam)
        ss = math.hypot(cU2 * sl, cU1 * sU2 - sU1 * cU2 * cl)
        if ss == 0:
            return 0.0
        cs = sU1 * sU2 + cU1 * cU2 * cl
        sig = math.atan2(ss, cs)
        sa = cU1 * cU2 * sl / ss
        c2a = 1 - sa * sa
        c2sm = cs - 2 * sU1 * sU2 / c2a if c2a else 0.0
        C = _F / 16 * c2a * (4 + _F * (4 - 3 * c2a))
        prev = lam
        lam = L + (1 - C) * _F * sa * (sig + C * ss * (c2sm + C * cs * (-1 + 2 * c2sm * c2sm)))
        if abs(lam - prev) < 1e-12:
            break
    else:  # nearly antipodal: spherical great circle
        p1, p2 = math.radians(lat1), math.radians(lat2)
        h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(L / 2) ** 2
        return 2 * _R * math.asin(math.sqrt(h))
    u2 = c2a * (_A * _A - b * b) / (b * b)
    A = 1 + u2 / 16384 * (4096 + u2 * (-768 + u2 * (320 - 175 * u2)))
    B = u2 / 1024 * (256 + u2 * (-128 + u2 * (74 - 47 * u2)))
    ds = (
        B
        * ss
        * (
            c2sm
            + B
            / 4
            * (cs * (-1 + 2 * c2sm * c2sm) - B / 6 * c2sm * (-3 + 4 * ss * ss) * (-3 + 4 * c2sm * c2sm))
        )
    )
    return b * A * (sig - ds)


def geographic_distance_m(a: BaseGeometry, b: BaseGeometry) -> float:
    """Metres between the nearest points of two lon/lat geometries (0 when they intersect)."""
    if a.intersects(b):
        return 0.0
    p, q = nearest_points(a, b)
    return geodesic_m(p.x, p.y, q.x, q.y)


def metric_buffer_geographic(g: BaseGeometry, metres: float) -> BaseGeometry:
    """Buffer a lon/lat geometry by metres in an equirectangular projection about its centre."""
    c = g.envelope.centroid if not g.is_empty else shapely.Point(0, 0)
    k = math.cos(math.radians(c.y)) or 1e-12
    s = math.pi / 180 * _R

    def fwd(xy: np.ndarray) -> np.ndarray:
        return np.column_stack(((xy[:, 0] - c.x) * s * k, (xy[:, 1] - c.y) * s))

    def inv(xy: np.ndarray) -> np.ndarray:
        return np.column_stack((xy[:, 0] / (s * k) + c.x, xy[:, 1] / s + c.y))

    return shapely.transform(shapely.transform(g, fwd).buffer(metres), inv)
