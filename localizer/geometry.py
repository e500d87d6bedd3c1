"""The map answer as arrays for visibility: opaque straight lines, and the vertices (corners,
column edges) where exactly two of them meet, with those two lines.

Built from scratch per answer by :func:`prepare`, or, along a run whose answers overlap (each
query returns most of the last one's faces), by a :class:`GeometryCache` that works each
feature's lines and each vertex's legs out once and only selects them per answer. On a 30 m
query of an open-plan storey (a thousand features) that is the difference between rebuilding
thousands of small arrays per query and indexing a few.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bimloc.query.features import MapFeature

Line = tuple[MapFeature, np.ndarray, np.ndarray]
Leg = tuple[int, np.ndarray, float, bool]  # line index, unit direction away, length, vertex is its start
Vertex = tuple[MapFeature, np.ndarray, str, str | None]  # feature, point, landmark key, whose lines


@dataclass(frozen=True)
class MapGeometry:
    """One map answer prepared for :func:`bimloc.localizer.predict.predict` (world frame, m)."""

    lines: list[Line]
    A: np.ndarray  # (k, 2) line starts
    B: np.ndarray  # (k, 2) line ends
    vertex_features: list[MapFeature]  # (c,) the corner / column each vertex belongs to
    vertex_keys: list[str]  # (c,) stable landmark ids: the feature IRI (+ "#v<i>" for columns)
    vertices: np.ndarray  # (c, 2)
    leg_lines: np.ndarray  # (c, 2) indices into lines of the two lines meeting there
    leg_start: np.ndarray  # (c, 2) whether the vertex is that line's start
    leg_dirs: np.ndarray  # (c, 2, 2) unit directions along each leg, away from the vertex
    leg_lengths: np.ndarray  # (c, 2) m


def _feature_lines(f: MapFeature) -> list[Line]:
    if f.glass:
        return []  # the beam passes through glass: neither seen nor an occluder
    if f.kind == "wall_face":
        c = np.asarray(f.geometry.coords, dtype=float)[:, :2]
    elif f.kind == "column":
        c = np.asarray(f.geometry.exterior.coords, dtype=float)[:, :2]
    else:
        return []
    return [(f, c[i], c[i + 1]) for i in range(len(c) - 1) if np.hypot(*(c[i + 1] - c[i])) > 1e-6]


def _feature_vertices(f: MapFeature) -> list[Vertex]:
    """Corner points and column vertices, with the feature whose lines may meet there (None:
    any wall face; a column: its own outline)."""
    if f.kind == "corner":
        return [(f, np.asarray(f.geometry.coords[0][:2], dtype=float), f.iri, None)]
    if f.kind == "column" and not f.glass:
        ring = np.asarray(f.geometry.exterior.coords, dtype=float)[:-1, :2]
        return [(f, v, f"{f.iri}#v{i}", f.iri) for i, v in enumerate(ring)]
    return []


def _legs(starts: np.ndarray, ends: np.ndarray, j_a: np.ndarray, j_b: np.ndarray) -> list[Leg]:
    """Lines starting (``j_a``) or ending (``j_b``) at a point; collinear duplicates dropped."""
    out: list[Leg] = []
    for j, start in [*((j, True) for j in j_a), *((j, False) for j in j_b)]:
        d = (ends[j] - starts[j]) if start else (starts[j] - ends[j])
        n = float(np.hypot(*d))
        if all(abs(d @ o[1]) / n < 0.95 for o in out):
            out.append((int(j), d / n, n, start))
    return out


def _candidates(
    lines: list[Line], starts: np.ndarray, ends: np.ndarray, pts: list[Vertex]
) -> list[tuple[int, list[Leg]]]:
    """(index into ``pts``, its two legs) of the vertices where exactly two non-collinear lines
    of the allowed kind start or end within 2 cm."""
    if not pts or not len(lines):
        return []
    walls = np.array([f.kind == "wall_face" for f, _, _ in lines], dtype=bool)
    owner = np.array([f.iri for f, _, _ in lines], dtype=object)
    points = np.array([p for _, p, _, _ in pts])
    allowed = np.array([walls if o is None else owner == o for _, _, _, o in pts])  # (m, k)
    px, py = points[:, None, 0], points[:, None, 1]
    near_a = allowed & (np.hypot(px - starts[None, :, 0], py - starts[None, :, 1]) < 0.02)
    near_b = allowed & (np.hypot(px - ends[None, :, 0], py - ends[None, :, 1]) < 0.02)
    out = []
    for i in np.flatnonzero(near_a.any(axis=1) | near_b.any(axis=1)):
        legs = _legs(starts, ends, np.flatnonzero(near_a[i]), np.flatnonzero(near_b[i]))
        if len(legs) == 2:
            out.append((int(i), legs))
    return out


def _arrays(lines: list[Line]) -> tuple[np.ndarray, np.ndarray]:
    starts = np.array([a for _, a, _ in lines]).reshape(-1, 2)
    ends = np.array([b for _, _, b in lines]).reshape(-1, 2)
    return starts, ends


@dataclass(frozen=True)
class _Vertices:
    """Vertex candidates as arrays (the vertex part of a MapGeometry)."""

    features: list[MapFeature]
    keys: list[str]
    points: np.ndarray
    lines: np.ndarray
    start: np.ndarray
    dirs: np.ndarray
    lengths: np.ndarray

    @classmethod
    def of(cls, verts: list[tuple[Vertex, list[Leg]]]) -> _Vertices:
        return cls(
            [v[0] for v, _ in verts],
            [v[2] for v, _ in verts],
            np.array([v[1] for v, _ in verts]).reshape(-1, 2),
            np.array([[leg[0] for leg in legs] for _, legs in verts], dtype=int).reshape(-1, 2),
            np.array([[leg[3] for leg in legs] for _, legs in verts], dtype=bool).reshape(-1, 2),
            np.array([[leg[1] for leg in legs] for _, legs in verts]).reshape(-1, 2, 2),
            np.array([[leg[2] for leg in legs] for _, legs in verts]).reshape(-1, 2),
        )

    def take(self, idx: np.ndarray, lines: np.ndarray) -> _Vertices:
        """These vertices (``idx``), their legs renumbered (``lines``: old line -> new)."""
        return _Vertices(
            [self.features[i] for i in idx],
            [self.keys[i] for i in idx],
            self.points[idx],
            lines[self.lines[idx]],
            self.start[idx],
            self.dirs[idx],
            self.lengths[idx],
        )

    def __add__(self, other: _Vertices) -> _Vertices:
        return _Vertices(
            self.features + other.features,
            self.keys + other.keys,
            *(np.concatenate([x, y]) for x, y in zip(self._arrays(), other._arrays(), strict=True)),
        )

    def _arrays(self) -> tuple[np.ndarray, ...]:
        return self.points, self.lines, self.start, self.dirs, self.lengths


def _geometry(lines: list[Line], starts: np.ndarray, ends: np.ndarray, v: _Vertices) -> MapGeometry:
    return MapGeometry(lines, starts, ends, v.features, v.keys, v.points, v.lines, v.start, v.dirs, v.lengths)


def prepare(features: list[MapFeature]) -> MapGeometry:
    """Lines and vertex candidates of one map answer, from scratch."""
    lines = [line for f in features for line in _feature_lines(f)]
    starts, ends = _arrays(lines)
    pts = [v for f in features for v in _feature_vertices(f)]
    found = [(pts[i], legs) for i, legs in _candidates(lines, starts, ends, pts)]
    return _geometry(lines, starts, ends, _Vertices.of(found))


@dataclass
class GeometryCache:
    """:func:`prepare` for the overlapping answers of one run. Every line seen gets a run-wide
    index; an answer selects its features' lines by index, and the vertices whose two legs it
    contains. The result equals ``prepare(features)`` up to the order of the vertices.

    A vertex's legs are the lines within 2 cm of it; each such line lies within the query
    radius whenever the vertex lies 5 cm inside it, so legs found then hold for the run. The
    few vertices nearer an answer's edge are worked out afresh from that answer."""

    _line_ids: dict[str, np.ndarray] = field(default_factory=dict)  # feature IRI -> its lines
    _slot: dict[str, int] = field(default_factory=dict)  # feature IRI -> run-wide number
    _lines: list[Line] = field(default_factory=list)
    _A: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    _B: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    _vertices: dict[str, list[Vertex]] = field(default_factory=dict)
    _examined: set[str] = field(default_factory=set)  # vertex keys whose legs are settled
    _found: list[tuple[Vertex, list[Leg]]] = field(default_factory=list)  # legs: run-wide lines
    _found_arrays: _Vertices = field(default_factory=lambda: _Vertices.of([]))
    _found_slot: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    def _add(self, features: list[MapFeature]) -> None:
        new = [f for f in features if f.iri not in self._line_ids]
        if not new:
            return
        n = len(self._lines)
        for f in new:
            ls = _feature_lines(f)
            self._slot[f.iri] = len(self._slot)
            self._line_ids[f.iri] = np.arange(n, n + len(ls))
            self._lines.extend(ls)
            self._vertices[f.iri] = _feature_vertices(f)
            n += len(ls)
        self._A, self._B = _arrays(self._lines)

    def prepare(self, features: list[MapFeature], centre: np.ndarray, radius: float) -> MapGeometry:
        """The geometry of one answer of ``near(centre, radius)``."""
        self._add(features)
        sel = np.concatenate([self._line_ids[f.iri] for f in features] + [np.zeros(0, dtype=int)])
        lines = [self._lines[i] for i in sel]
        starts, ends = self._A[sel], self._B[sel]
        local = np.full(len(self._lines), -1)
        local[sel] = np.arange(len(sel))
        todo = [v for f in features for v in self._vertices[f.iri] if v[2] not in self._examined]
        at = np.array([v[1] for v in todo]).reshape(-1, 2) - centre
        inner = (np.hypot(at[:, 0], at[:, 1]) < radius - 0.05).tolist()
        extra: list[tuple[Vertex, list[Leg]]] = []  # near the answer's edge: for this answer only
        grown = False
        for i, legs in _candidates(lines, starts, ends, todo):
            if inner[i]:
                self._found.append((todo[i], [(int(sel[j]), d, n, s) for j, d, n, s in legs]))
                grown = True
            else:
                extra.append((todo[i], legs))
        self._examined.update(v[2] for v, ok in zip(todo, inner, strict=True) if ok)
        if grown:
            self._found_arrays = _Vertices.of(self._found)
            self._found_slot = np.array([self._slot[v[0].iri] for v, _ in self._found], dtype=int)
        here = np.zeros(len(self._slot), dtype=bool)
        here[[self._slot[f.iri] for f in features]] = True
        found = self._found_arrays
        take = np.flatnonzero(here[self._found_slot] & (local[found.lines] >= 0).all(axis=1))
        return _geometry(lines, starts, ends, found.take(take, local) + _Vertices.of(extra))
