"""Which of the queried map features the laser should see from the predicted pose.

The map is asked first (the paper's map-query-first idea); this module then removes what the
sensor cannot see: out of range, outside the field of view, or hidden behind other map geometry.
Glass is neither seen nor an occluder (the beam passes through it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bimloc import se2
from bimloc.localizer.rays import first_hits
from bimloc.query.features import MapFeature


@dataclass(frozen=True, slots=True)
class Sensor:
    """The laser in the base frame: a 2x3 affine mount (mirrored when upside down) and limits."""

    mount: np.ndarray
    angle_min: float
    angle_max: float
    range_min: float
    range_max: float

    @property
    def origin(self) -> np.ndarray:
        return self.mount[:, 2]

    def sees(self, base_points: np.ndarray) -> np.ndarray:
        """Points (base frame) within the sensor's field of view and range."""
        local = np.linalg.solve(self.mount[:, :2], (base_points - self.origin).T).T
        r = np.hypot(local[:, 0], local[:, 1])
        a = np.arctan2(local[:, 1], local[:, 0])
        return (r <= self.range_max) & (r >= self.range_min) & (a >= self.angle_min) & (a <= self.angle_max)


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


@dataclass(frozen=True, slots=True)
class Prediction:
    walls: list[VisibleWall]
    points: list[VisiblePoint]
    occluders: tuple[np.ndarray, np.ndarray]  # segment starts / ends of opaque map geometry


@dataclass(frozen=True)
class MapGeometry:
    """The queried features prepared once per map answer: opaque straight lines as arrays, and
    the corner / column vertex candidates with the lines that meet there."""

    lines: list[tuple[MapFeature, np.ndarray, np.ndarray]]
    A: np.ndarray  # (k, 2) line starts
    B: np.ndarray  # (k, 2) line ends
    candidates: list[tuple[MapFeature, np.ndarray, list[tuple[int, np.ndarray, float, bool]], str]]


def _lines(features: list[MapFeature]) -> list[tuple[MapFeature, np.ndarray, np.ndarray]]:
    out = []
    for f in features:
        if f.glass:
            continue  # the beam passes through glass: neither seen nor an occluder
        if f.kind == "wall_face":
            c = np.asarray(f.geometry.coords, dtype=float)[:, :2]
        elif f.kind == "column":
            c = np.asarray(f.geometry.exterior.coords, dtype=float)[:, :2]
        else:
            continue
        out.extend((f, c[i], c[i + 1]) for i in range(len(c) - 1) if np.hypot(*(c[i + 1] - c[i])) > 1e-6)
    return out


def _legs(
    A: np.ndarray, B: np.ndarray, j_a: np.ndarray, j_b: np.ndarray
) -> list[tuple[int, np.ndarray, float, bool]]:
    """Lines starting (``j_a``) or ending (``j_b``) at a point: (index, unit direction away from
    it, length, whether the point is the line's start); collinear duplicates dropped."""
    out: list[tuple[int, np.ndarray, float, bool]] = []
    for j, start in [*((j, True) for j in j_a), *((j, False) for j in j_b)]:
        d = (B[j] - A[j]) if start else (A[j] - B[j])
        n = float(np.hypot(*d))
        if all(abs(d @ o[1]) / n < 0.95 for o in out):
            out.append((int(j), d / n, n, start))
    return out


def prepare(features: list[MapFeature]) -> MapGeometry:
    lines = _lines(features)
    A = np.array([a for _, a, _ in lines]).reshape(-1, 2)
    B = np.array([b for _, _, b in lines]).reshape(-1, 2)
    walls = np.array([f.kind == "wall_face" for f, _, _ in lines], dtype=bool)
    owner = np.array([f.iri for f, _, _ in lines], dtype=object)
    pts: list[tuple[MapFeature, np.ndarray, str, np.ndarray]] = []  # feature, point, key, allowed lines
    for f in features:
        if f.kind == "corner":
            pts.append((f, np.asarray(f.geometry.coords[0][:2], dtype=float), f.iri, walls))
        elif f.kind == "column" and not f.glass:
            mine = owner == f.iri
            ring = np.asarray(f.geometry.exterior.coords, dtype=float)[:-1, :2]
            pts.extend((f, v, f"{f.iri}#v{i}", mine) for i, v in enumerate(ring))
    cands = []
    if pts and len(lines):
        P = np.array([p for _, p, _, _ in pts])
        allowed = np.array([m for _, _, _, m in pts])  # (m, k)
        near_a = allowed & (np.hypot(P[:, None, 0] - A[None, :, 0], P[:, None, 1] - A[None, :, 1]) < 0.02)
        near_b = allowed & (np.hypot(P[:, None, 0] - B[None, :, 0], P[:, None, 1] - B[None, :, 1]) < 0.02)
        for i in np.flatnonzero(near_a.any(axis=1) | near_b.any(axis=1)):
            f, p, key, _ = pts[i]
            legs = _legs(A, B, np.flatnonzero(near_a[i]), np.flatnonzero(near_b[i]))
            if len(legs) == 2:
                cands.append((f, p, legs, key))
    return MapGeometry(lines, A, B, cands)


def predict(
    features: list[MapFeature] | MapGeometry, pose: np.ndarray, sensor: Sensor, rays: int = 360
) -> Prediction:
    """Cast a fan of rays over the sensor's field of view against the opaque map geometry: a
    wall face is visible where rays hit it first (that gives its visible interval), a corner or
    column vertex where rays hit both faces that meet there close to it (so the scan can show an
    L-shape). Glass neither shows nor hides anything."""
    geo = features if isinstance(features, MapGeometry) else prepare(features)
    lines, A, B = geo.lines, geo.A, geo.B
    if not lines:
        return Prediction([], [], (A, B))
    origin = se2.from_frame(pose, sensor.origin[None, :])[0]
    ang = np.linspace(sensor.angle_min, sensor.angle_max, rays)
    local = np.stack([np.cos(ang), np.sin(ang)], axis=1) @ sensor.mount[:, :2].T
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dirs = local @ np.array([[c, s], [-s, c]])
    dist, k, u = first_hits(origin, dirs, A, B)
    ok = (k >= 0) & (dist <= sensor.range_max) & (dist >= sensor.range_min)
    k, u, dist = k[ok], u[ok], dist[ok]
    L = np.hypot(*(B - A).T)
    along = u * L[k]
    spacing = dist * (ang[1] - ang[0] if rays > 1 else 0.01)
    order = np.argsort(k, kind="stable")
    ks, starts = np.unique(k[order], return_index=True)
    groups = dict(zip(ks.tolist(), np.split(order, starts[1:]), strict=True)) if len(ks) else {}
    walls: list[VisibleWall] = []
    for j, idx in groups.items():
        f, a, b = lines[j]
        if f.kind == "wall_face":
            pad = float(spacing[idx].max())
            walls.append(VisibleWall(f, a, b, float(along[idx].min()) - pad, float(along[idx].max()) + pad))
    points: list[VisiblePoint] = []
    for f, p, legs, key in geo.candidates:
        if all(_seen_near(groups.get(j), along, spacing, L[j], start) for j, _, _, start in legs):
            points.append(
                VisiblePoint(
                    f, p, np.array([d for _, d, _, _ in legs]), np.array([n for _, _, n, _ in legs]), key
                )
            )
    return Prediction(walls, points, (A, B))


def _seen_near(
    idx: np.ndarray | None, along: np.ndarray, spacing: np.ndarray, length: float, start: bool
) -> bool:
    """Whether rays hit the line close to the vertex at its start (or end)."""
    if idx is None:
        return False
    d = along[idx] if start else length - along[idx]
    return bool((d <= 0.1 + 2 * spacing[idx]).any())
