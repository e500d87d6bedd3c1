"""Which of the queried map features the laser should see from the predicted pose.

The map is asked first (the paper's map-query-first idea); this module then removes what the
sensor cannot see: out of range, outside the field of view, or hidden behind other map geometry.
Glass is neither seen nor an occluder (the beam passes through it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bimloc.localizer import se2
from bimloc.localizer.rays import blocked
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


def _lines(features: list[MapFeature]) -> list[tuple[MapFeature, np.ndarray, np.ndarray]]:
    out = []
    for f in features:
        if f.kind == "wall_face":
            c = np.asarray(f.geometry.coords, dtype=float)[:, :2]
        elif f.kind == "column":
            c = np.asarray(f.geometry.exterior.coords, dtype=float)[:, :2]
        else:
            continue
        out.extend((f, c[i], c[i + 1]) for i in range(len(c) - 1) if np.hypot(*(c[i + 1] - c[i])) > 1e-6)
    return out


def occluders(features: list[MapFeature]) -> tuple[np.ndarray, np.ndarray]:
    lines = [(a, b) for f, a, b in _lines(features) if not f.glass]
    if not lines:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.array([a for a, _ in lines]), np.array([b for _, b in lines])


def _visible(
    pose: np.ndarray, sensor: Sensor, occ: tuple[np.ndarray, np.ndarray], world: np.ndarray
) -> np.ndarray:
    if len(world) == 0:
        return np.zeros(0, dtype=bool)
    origin = se2.from_frame(pose, sensor.origin[None, :])[0]
    return sensor.sees(se2.to_frame(pose, world)) & ~blocked(origin, world, occ[0], occ[1])


def predict(features: list[MapFeature], pose: np.ndarray, sensor: Sensor, step: float = 0.15) -> Prediction:
    """Visible walls (with the visible interval along each) and visible corner/column points
    (with both faces that meet there in sight, so the scan can show an L-shape)."""
    occ = occluders(features)
    lines = _lines(features)
    walls: list[VisibleWall] = []
    samples, owner, offsets = [], [], []
    for i, (f, a, b) in enumerate(lines):
        if f.kind != "wall_face" or f.glass:
            continue
        length = float(np.hypot(*(b - a)))
        s = np.linspace(0.02, length - 0.02, max(3, int(length / step) + 1))
        samples.append(a + np.outer(s / length, b - a))
        owner.append(np.full(len(s), i))
        offsets.append(s)
    if samples:
        vis = _visible(pose, sensor, occ, np.concatenate(samples))
        own, off = np.concatenate(owner), np.concatenate(offsets)
        for i in np.unique(own[vis]):
            f, a, b = lines[i]
            s = off[(own == i) & vis]
            walls.append(VisibleWall(f, a, b, float(s.min()) - step / 2, float(s.max()) + step / 2))
    points = _points(features, lines, pose, sensor, occ)
    return Prediction(walls, points, occ)


def _points(
    features: list[MapFeature],
    lines: list[tuple[MapFeature, np.ndarray, np.ndarray]],
    pose: np.ndarray,
    sensor: Sensor,
    occ: tuple[np.ndarray, np.ndarray],
) -> list[VisiblePoint]:
    """Corners (with the wall faces ending there) and convex column vertices."""
    cands: list[tuple[MapFeature, np.ndarray, np.ndarray, np.ndarray, str]] = []
    if any(f.kind == "corner" for f in features):
        ends = np.array([[a, b] for _, a, b in lines if _.kind == "wall_face"]).reshape(-1, 2, 2)
        for f in features:
            if f.kind != "corner":
                continue
            p = np.asarray(f.geometry.coords[0][:2], dtype=float)
            near = np.hypot(*(ends - p).transpose(2, 0, 1)) < 0.02  # (k, 2): which end touches p
            legs = [ends[k, 1 - j] - p for k, j in zip(*np.nonzero(near), strict=True)]
            legs = _distinct(legs)
            if len(legs) == 2:
                cands.append((f, p, *_unit(legs), f.iri))
    for f in features:
        if f.kind != "column" or f.glass:
            continue
        c = np.asarray(f.geometry.exterior.coords, dtype=float)[:-1, :2]
        for k in range(len(c)):
            prev, nxt = c[k - 1] - c[k], c[(k + 1) % len(c)] - c[k]
            cands.append((f, c[k], *_unit([prev, nxt]), f"{f.iri}#v{k}"))
    if not cands:
        return []
    # the point and a spot 8 cm along each of its faces must all be in sight
    pts = np.array([c[1] for c in cands])
    leg_spots = np.concatenate([pts + 0.08 * np.array([c[2][j] for c in cands]) for j in (0, 1)])
    vis = _visible(pose, sensor, occ, np.concatenate([pts, leg_spots])).reshape(3, -1).all(axis=0)
    return [
        VisiblePoint(f, p, legs, lens, key)
        for (f, p, legs, lens, key), v in zip(cands, vis, strict=True)
        if v
    ]


def _distinct(legs: list[np.ndarray]) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for v in legs:
        u = v / np.hypot(*v)
        if all(abs(u @ (w / np.hypot(*w))) < 0.95 for w in out):
            out.append(v)
    return out


def _unit(legs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    arr = np.array(legs, dtype=float)
    lens = np.hypot(arr[:, 0], arr[:, 1])
    return arr / lens[:, None], lens
