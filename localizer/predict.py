"""Which of the queried map features the laser should see from the predicted pose.

The map is asked first (the paper's map-query-first idea); this module then removes what the
sensor cannot see: out of range, outside the field of view, or hidden behind other map geometry.
Glass is neither seen nor an occluder (the beam passes through it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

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

    @cached_property
    def legs(self) -> tuple[np.ndarray, np.ndarray]:
        """Per candidate, its two lines ((c, 2) indices) and whether the vertex is each line's
        start ((c, 2) bool), for the vectorised visibility test."""
        j = np.array([[leg[0] for leg in c[2]] for c in self.candidates], dtype=int).reshape(-1, 2)
        start = np.array([[leg[3] for leg in c[2]] for c in self.candidates], dtype=bool).reshape(-1, 2)
        return j, start

    @cached_property
    def visible_points(self) -> list[VisiblePoint]:
        """One VisiblePoint per candidate (built once; predict picks the visible ones)."""
        return [
            VisiblePoint(
                f, p, np.array([d for _, d, _, _ in legs]), np.array([n for _, _, n, _ in legs]), key
            )
            for f, p, legs, key in self.candidates
        ]


def _feature_lines(f: MapFeature) -> list[tuple[MapFeature, np.ndarray, np.ndarray]]:
    if f.glass:
        return []  # the beam passes through glass: neither seen nor an occluder
    if f.kind == "wall_face":
        c = np.asarray(f.geometry.coords, dtype=float)[:, :2]
    elif f.kind == "column":
        c = np.asarray(f.geometry.exterior.coords, dtype=float)[:, :2]
    else:
        return []
    return [(f, c[i], c[i + 1]) for i in range(len(c) - 1) if np.hypot(*(c[i + 1] - c[i])) > 1e-6]


def _lines(features: list[MapFeature]) -> list[tuple[MapFeature, np.ndarray, np.ndarray]]:
    return [line for f in features for line in _feature_lines(f)]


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


def _vertices(features: list[MapFeature]) -> list[tuple[MapFeature, np.ndarray, str, str | None]]:
    """Corner points and column vertices: (feature, point, landmark key, the feature whose lines
    may meet there: None = any wall face, else the column's own outline)."""
    pts: list[tuple[MapFeature, np.ndarray, str, str | None]] = []
    for f in features:
        if f.kind == "corner":
            pts.append((f, np.asarray(f.geometry.coords[0][:2], dtype=float), f.iri, None))
        elif f.kind == "column" and not f.glass:
            ring = np.asarray(f.geometry.exterior.coords, dtype=float)[:-1, :2]
            pts.extend((f, v, f"{f.iri}#v{i}", f.iri) for i, v in enumerate(ring))
    return pts


def _candidates(
    lines: list[tuple[MapFeature, np.ndarray, np.ndarray]],
    A: np.ndarray,
    B: np.ndarray,
    pts: list[tuple[MapFeature, np.ndarray, str, str | None]],
) -> list[tuple[MapFeature, np.ndarray, list[tuple[int, np.ndarray, float, bool]], str]]:
    """The vertices where exactly two non-collinear lines (of the allowed kind) meet."""
    if not pts or not len(lines):
        return []
    walls = np.array([f.kind == "wall_face" for f, _, _ in lines], dtype=bool)
    owner = np.array([f.iri for f, _, _ in lines], dtype=object)
    P = np.array([p for _, p, _, _ in pts])
    allowed = np.array([walls if o is None else owner == o for _, _, _, o in pts])  # (m, k)
    near_a = allowed & (np.hypot(P[:, None, 0] - A[None, :, 0], P[:, None, 1] - A[None, :, 1]) < 0.02)
    near_b = allowed & (np.hypot(P[:, None, 0] - B[None, :, 0], P[:, None, 1] - B[None, :, 1]) < 0.02)
    cands = []
    for i in np.flatnonzero(near_a.any(axis=1) | near_b.any(axis=1)):
        f, p, key, _ = pts[i]
        legs = _legs(A, B, np.flatnonzero(near_a[i]), np.flatnonzero(near_b[i]))
        if len(legs) == 2:
            cands.append((f, p, legs, key))
    return cands


def prepare(features: list[MapFeature]) -> MapGeometry:
    """Lines and vertex candidates of one map answer, from scratch."""
    lines = _lines(features)
    A = np.array([a for _, a, _ in lines]).reshape(-1, 2)
    B = np.array([b for _, _, b in lines]).reshape(-1, 2)
    return MapGeometry(lines, A, B, _candidates(lines, A, B, _vertices(features)))


@dataclass
class GeometryCache:
    """:func:`prepare` for a sequence of overlapping map answers (one run): each feature's lines
    and each vertex's legs are worked out once, the first time they come back, and the arrays of
    a new answer are put together from them. The result equals ``prepare(features)`` (up to the
    order of a vertex's two legs).

    A vertex's legs are the lines within 2 cm of it; every such line lies within the query
    radius whenever the vertex lies 5 cm inside it, so legs found then are kept for the run
    (legs of vertices nearer the query's edge are worked out again each time)."""

    _lines: dict[str, list[tuple[MapFeature, np.ndarray, np.ndarray]]] = field(default_factory=dict)
    _vertices: dict[str, list[tuple[MapFeature, np.ndarray, str, str | None]]] = field(default_factory=dict)
    _legs: dict[str, list[tuple[str, int, np.ndarray, float, bool]] | None] = field(default_factory=dict)

    def prepare(self, features: list[MapFeature], centre: np.ndarray, radius: float) -> MapGeometry:
        for f in features:
            if f.iri not in self._lines:
                self._lines[f.iri] = _feature_lines(f)
                self._vertices[f.iri] = _vertices([f])
        per = [self._lines[f.iri] for f in features]
        lines = [line for ls in per for line in ls]
        A = np.array([a for _, a, _ in lines]).reshape(-1, 2)
        B = np.array([b for _, _, b in lines]).reshape(-1, 2)
        first: dict[str, int] = {}  # feature iri -> index of its first line in this answer
        count = 0
        for f, ls in zip(features, per, strict=True):
            first[f.iri] = count
            count += len(ls)
        pts = [v for f in features for v in self._vertices[f.iri]]
        todo = [p for p in pts if p[2] not in self._legs]
        fresh = {c[3]: c for c in _candidates(lines, A, B, todo)}
        cands = []
        for f, p, key, _ in pts:
            if key in fresh:
                c = fresh[key]
                cands.append(c)
                if np.hypot(*(p - centre)) < radius - 0.05:
                    self._legs[key] = [
                        (lines[j][0].iri, j - first[lines[j][0].iri], d, length, at_start)
                        for j, d, length, at_start in c[2]
                    ]
                continue
            if key not in self._legs:
                if np.hypot(*(p - centre)) < radius - 0.05:
                    self._legs[key] = None  # not a candidate (not exactly two lines meet there)
                continue
            known = self._legs[key]
            if known is None or any(o not in first for o, *_ in known):
                continue
            cands.append((f, p, [(first[o] + i, d, length, at) for o, i, d, length, at in known], key))
        return MapGeometry(lines, A, B, cands)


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
    (:func:`~bimloc.localizer.rays.first_hits`, or the brute-force oracle)."""
    geo = features if isinstance(features, MapGeometry) else prepare(features)
    lines, A, B = geo.lines, geo.A, geo.B
    if not lines:
        return Prediction([], [], (A, B))
    origin = se2.from_frame(pose, sensor.origin[None, :])[0]
    ang = np.linspace(sensor.angle_min, sensor.angle_max, rays)
    local = np.stack([np.cos(ang), np.sin(ang)], axis=1) @ sensor.mount[:, :2].T
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dirs = local @ np.array([[c, s], [-s, c]])
    dist, k, u = caster(origin, dirs, A, B)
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
    walls = [
        VisibleWall(lines[j][0], lines[j][1], lines[j][2], float(lo[j] - pad[j]), float(hi[j] + pad[j]))
        for j in np.unique(k)
        if lines[j][0].kind == "wall_face"
    ]
    # a vertex shows where a ray hits each of its lines within 0.1 m (+ 2 beam spacings) of it
    near_start, near_end = np.full(nl, np.inf), np.full(nl, np.inf)
    np.minimum.at(near_start, k, along - 2 * spacing)
    np.minimum.at(near_end, k, L[k] - along - 2 * spacing)
    j, start = geo.legs
    seen = (np.where(start, near_start[j], near_end[j]) <= 0.1).all(axis=1)
    points = [geo.visible_points[i] for i in np.flatnonzero(seen)]
    return Prediction(walls, points, (A, B))
