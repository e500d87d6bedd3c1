"""Which of the queried map features the laser should see from the predicted pose.

The map is asked first (the paper's map-query-first idea); this module then removes what the
sensor cannot see: out of range, outside the field of view, or hidden behind other map geometry.
Glass is neither seen nor an occluder (the beam passes through it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bimloc.core import se2
from bimloc.core.bag import Sensor
from bimloc.core.raycast import first_hits
from bimloc.localizer.geometry import MapGeometry, prepare
from bimloc.query.features import MapFeature


@dataclass(frozen=True, slots=True)
class VisibleWall:
    feature: MapFeature
    a: np.ndarray  # straight part of the face, world frame
    b: np.ndarray
    s0: float  # visible interval along a -> b (m)
    s1: float


@dataclass(frozen=True, slots=True)
class VisiblePoint:
    feature: MapFeature
    point: np.ndarray  # world frame
    legs: np.ndarray  # (2, 2) unit directions of the faces meeting there, world frame
    leg_lengths: np.ndarray  # (2,) length of those faces (m)
    landmark: str  # a stable id for the point variable: feature IRI + vertex
    # a corner's wall faces: (face IRI, its unit normal perp(b - a) / |b - a|, its element); a
    # wall that stands elsewhere takes its corners with it
    faces: tuple[tuple[str, np.ndarray, str], ...] = ()


@dataclass(frozen=True, slots=True)
class Prediction:
    walls: list[VisibleWall]
    points: list[VisiblePoint]
    occluders: tuple[np.ndarray, np.ndarray]  # segment starts / ends of opaque map geometry


def predict(
    features: list[MapFeature] | MapGeometry,
    pose: np.ndarray,
    sensor: Sensor,
    rays: int = 360,
    caster: Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]] = first_hits,
) -> Prediction:
    """Cast a fan of rays over the sensor's field of view against the opaque map geometry: a
    wall face is visible where rays hit it first (that gives its visible interval), a corner or
    column vertex where rays hit both faces that meet there close to it (so the scan can show an
    L-shape). Glass neither shows nor hides anything. ``caster`` is the ray caster
    (:func:`~bimloc.core.raycast.first_hits`, or the brute-force oracle)."""
    geo = features if isinstance(features, MapGeometry) else prepare(features)
    lines, A, B = geo.lines, geo.A, geo.B
    if not lines:
        return Prediction([], [], (A, B))
    origin = se2.from_frame(pose, sensor.origin[None, :])[0]
    ang = np.linspace(sensor.angle_min, sensor.angle_max, rays)
    local = np.stack([np.cos(ang), np.sin(ang)], axis=1) @ sensor.mount[:, :2].T
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dirs = local @ np.array([[c, s], [-s, c]])
    dist, k, u = caster(origin, dirs, A, B, sensor.range_max)
    ok = (k >= 0) & (dist <= sensor.range_max) & (dist >= sensor.range_min)
    k, u, dist = k[ok], u[ok], dist[ok]
    L = np.hypot(*(B - A).T)
    along = u * L[k]
    spacing = dist * (ang[1] - ang[0] if rays > 1 else 0.01)
    nl = len(lines)
    lo, hi, pad = np.full(nl, np.inf), np.full(nl, -np.inf), np.full(nl, -np.inf)
    np.minimum.at(lo, k, along)
    np.maximum.at(hi, k, along)
    np.maximum.at(pad, k, spacing)
    hit = np.unique(k)
    walls = [
        VisibleWall(lines[j][0], lines[j][1], lines[j][2], s0, s1)
        for j, s0, s1 in zip(hit.tolist(), (lo - pad)[hit].tolist(), (hi + pad)[hit].tolist(), strict=True)
        if lines[j][0].kind == "wall_face"
    ]
    # a vertex shows where a ray hits each of its lines within 0.1 m (+ 2 beam spacings) of it
    near_start, near_end = np.full(nl, np.inf), np.full(nl, np.inf)
    np.minimum.at(near_start, k, along - 2 * spacing)
    np.minimum.at(near_end, k, L[k] - along - 2 * spacing)
    j = geo.leg_lines
    seen = (np.where(geo.leg_start, near_start[j], near_end[j]) <= 0.1).all(axis=1)
    points = [
        VisiblePoint(
            geo.vertex_features[i],
            geo.vertices[i],
            geo.leg_dirs[i],
            geo.leg_lengths[i],
            geo.vertex_keys[i],
            _corner_faces(lines, geo.leg_lines[i]) if geo.vertex_features[i].kind == "corner" else (),
        )
        for i in np.flatnonzero(seen)
    ]
    return Prediction(walls, points, (A, B))


def _corner_faces(lines, legs: np.ndarray) -> tuple[tuple[str, np.ndarray, str], ...]:
    """The wall faces meeting at a corner, with their normals (the offset's direction)."""
    out = []
    for j in legs:
        f, a, b = lines[int(j)]
        d = b - a
        out.append((f.iri, np.array([-d[1], d[0]]) / np.hypot(*d), f.element))
    return tuple(out)
