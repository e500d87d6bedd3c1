"""Wall faces: what a planar LiDAR at the cut height can actually see of a storey's walls.

The cuts of all walls (and of the columns, which occlude them) are merged into one outline; its
boundary is the visible surface. Every piece of that boundary is attributed to the wall it lies
on, preferring a wall the piece runs parallel to (a face) over one it crosses (an end cap or a
door jamb). An end cap that continues another wall's face in a straight line belongs to that face
(the outer corner of an L-joint), so faces run corner to corner as in the paper's Fig. 4, and
door openings (already cut from the meshes) split faces.

Faces run with the wall material on their left (merged outlines are oriented counter-clockwise).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import shapely


@dataclass(frozen=True)
class Outline:
    """One element's cut at the storey's cut height, in the storey frame (metres)."""

    index: int
    iri: str
    is_wall: bool  # False: an occluder only (a column)
    polygon: shapely.MultiPolygon
    axis: shapely.LineString | None = None  # walls: the direction reference for faces


@dataclass(frozen=True)
class Piece:
    """A run of the visible boundary belonging to one outline."""

    owner: int | None  # Outline.index
    is_face: bool
    coords: np.ndarray  # (n, 2)

    @property
    def start_dir(self) -> np.ndarray:
        return _unit(self.coords[1] - self.coords[0])

    @property
    def end_dir(self) -> np.ndarray:
        return _unit(self.coords[-1] - self.coords[-2])


@dataclass(frozen=True)
class WallGeometry:
    """Tolerances (metres, degrees) that turn the cut section of walls into faces: what gaps are
    closed, what belongs to an outline, and when a face continues, turns or is noise."""

    eps: float = 0.005  # gaps narrower than 2*eps between elements are closed before the union
    tol: float = 0.01  # a boundary piece belongs to an outline closer than this
    parallel_deg: float = 25.0  # a piece within this angle of a wall's axis is one of its faces
    collinear_deg: float = 5.0  # an end cap this close to straight continues the next face
    split_deg: float = 30.0  # a face turning more than this is split in two
    min_length: float = 0.02  # faces shorter than this are noise


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def wall_axis(polygon: shapely.MultiPolygon) -> shapely.LineString:
    """A direction reference for a wall without an Axis representation: the long centreline of
    its minimum rotated rectangle."""
    rect = np.asarray(shapely.minimum_rotated_rectangle(polygon).exterior.coords)[:4]
    e0, e1 = rect[1] - rect[0], rect[2] - rect[1]
    if np.linalg.norm(e0) >= np.linalg.norm(e1):
        return shapely.LineString([(rect[0] + rect[3]) / 2, (rect[1] + rect[2]) / 2])
    return shapely.LineString([(rect[0] + rect[1]) / 2, (rect[3] + rect[2]) / 2])


def _axis_dirs(axes: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Unit tangent of each axis at the point of it nearest to each point (pairwise arrays)."""
    s = shapely.line_locate_point(axes, points)
    length = shapely.length(axes)
    delta = np.minimum(0.05, length / 2)
    a = shapely.get_coordinates(shapely.line_interpolate_point(axes, np.clip(s - delta, 0, length)))
    b = shapely.get_coordinates(shapely.line_interpolate_point(axes, np.clip(s + delta, 0, length)))
    return _unit(b - a)


class Attributor:
    """Assigns boundary sub-edges to outlines."""

    def __init__(self, outlines: list[Outline], cfg: WallGeometry) -> None:
        self.outlines = outlines
        self.cfg = cfg
        self.polys = np.array([o.polygon for o in outlines], dtype=object)
        self.bounds = shapely.boundary(self.polys)
        self.tree = shapely.STRtree(self.polys)
        self.axes = np.array([o.axis if o.is_wall else None for o in outlines], dtype=object)
        self.is_wall = np.array([o.is_wall for o in outlines])
        self.index = np.array([o.index for o in outlines])
        verts = [shapely.get_coordinates(o.polygon) for o in outlines]
        self.vertices = shapely.points(np.concatenate(verts)) if verts else np.array([])
        self.vtree = shapely.STRtree(self.vertices)

    def split_points(self, ring: shapely.LineString) -> np.ndarray:
        """Positions along ``ring`` of its own vertices and of every outline vertex on it: where
        the owner of the boundary may change."""
        coords = np.asarray(ring.coords)
        own = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(coords, axis=0), axis=1))])
        idx = self.vtree.query(ring, predicate="dwithin", distance=self.cfg.tol)
        other = shapely.line_locate_point(ring, self.vertices[idx]) if len(idx) else np.array([])
        pos = np.unique(np.concatenate([own, other]))
        keep = np.concatenate([[True], np.diff(pos) > 1e-4])
        pos = pos[keep]
        pos[-1] = own[-1]
        return pos

    def assign(self, mids: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(owner index or -1, is_face) for each sub-edge given its midpoint and direction."""
        n = len(mids)
        owner = np.full(n, -1)
        face = np.zeros(n, dtype=bool)
        points = shapely.points(mids)
        pi, oi = self.tree.query(points, predicate="dwithin", distance=self.cfg.tol)
        if not len(pi):
            return owner, face
        dist = shapely.distance(points[pi], self.bounds[oi])
        wall = self.is_wall[oi]
        parallel = np.zeros(len(pi), dtype=bool)
        if wall.any():
            w = np.nonzero(wall)[0]
            tang = _axis_dirs(self.axes[oi[w]], points[pi[w]])
            cos = np.abs(np.einsum("ij,ij->i", tang, dirs[pi[w]]))
            parallel[w] = cos >= math.cos(math.radians(self.cfg.parallel_deg))
        # best candidate per sub-edge: parallel walls first, then nearest
        order = np.lexsort((dist, ~parallel, pi))
        first = np.concatenate([[True], pi[order][1:] != pi[order][:-1]])
        best = order[first]
        owner[pi[best]] = self.index[oi[best]]
        face[pi[best]] = parallel[best]
        return owner, face


def _ring_pieces(ring: shapely.LineString, att: Attributor) -> list[Piece]:
    """The ring cut into sub-edges, attributed, caps folded into collinear faces, and merged into
    maximal runs of one owner."""
    pos = att.split_points(ring)
    pts = shapely.get_coordinates(shapely.line_interpolate_point(ring, pos))
    mids = shapely.get_coordinates(shapely.line_interpolate_point(ring, (pos[:-1] + pos[1:]) / 2))
    dirs = _unit(np.diff(pts, axis=0))
    owner, face = att.assign(mids, dirs)
    n = len(owner)
    cos_straight = math.cos(math.radians(att.cfg.collinear_deg))
    changed = True
    while changed:  # fold caps into a collinear neighbouring face of another wall
        changed = False
        for i in np.nonzero(~face)[0]:
            for j in ((i - 1) % n, (i + 1) % n):
                if face[j] and owner[j] != owner[i] and float(dirs[i] @ dirs[j]) >= cos_straight:
                    owner[i], face[i], changed = owner[j], True, True
                    break
    key = list(zip(owner.tolist(), face.tolist(), strict=True))
    breaks = [i for i in range(n) if key[i] != key[i - 1]]
    if not breaks:  # one owner all round (a free-standing round wall): one closed run
        return [Piece(int(owner[0]) if owner[0] >= 0 else None, bool(face[0]), pts)]
    pieces = []
    for k, start in enumerate(breaks):
        stop = breaks[(k + 1) % len(breaks)]
        idx = np.arange(start, stop if stop > start else stop + n) % n
        coords = np.vstack([pts[idx], pts[idx[-1] + 1]])  # pts[n] closes the ring
        o = int(owner[start])
        pieces.append(Piece(o if o >= 0 else None, bool(face[start]), coords))
    return pieces


def _split_turns(piece: Piece, cfg: WallGeometry) -> list[Piece]:
    """A face turning sharply is two faces (a bent wall seen from one side)."""
    c = piece.coords
    if len(c) < 3:
        return [piece]
    d = _unit(np.diff(c, axis=0))
    turn = np.einsum("ij,ij->i", d[:-1], d[1:]) < math.cos(math.radians(cfg.split_deg))
    cuts = [0, *(np.nonzero(turn)[0] + 1).tolist(), len(c) - 1]
    return [Piece(piece.owner, True, c[a : b + 1]) for a, b in itertools.pairwise(cuts)]


def _clean(coords: np.ndarray) -> np.ndarray:
    """Drop vertices on straight runs (left by the split points) so a face is its corners."""
    if len(coords) < 3:
        return coords
    d = _unit(np.diff(coords, axis=0))
    straight = np.abs(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]) < 1e-6
    straight &= np.einsum("ij,ij->i", d[:-1], d[1:]) > 0
    return coords[np.concatenate([[True], ~straight, [True]])]


def visible_rings(outlines: list[Outline], cfg: WallGeometry) -> list[list[Piece]]:
    """The boundary of the merged outlines, ring by ring, as attributed pieces in ring order."""
    if not outlines:
        return []
    grown = shapely.buffer(
        np.array([o.polygon for o in outlines], dtype=object), cfg.eps, join_style="mitre", mitre_limit=10.0
    )
    merged = shapely.buffer(shapely.union_all(grown), -cfg.eps, join_style="mitre", mitre_limit=10.0)
    merged = shapely.orient_polygons(merged)
    att = Attributor(outlines, cfg)
    rings: list[list[Piece]] = []
    for poly in shapely.get_parts(merged):
        if not isinstance(poly, shapely.Polygon) or poly.is_empty:
            continue
        for ring in (poly.exterior, *poly.interiors):
            line = shapely.LineString(ring.coords)
            if line.length < cfg.min_length:
                continue
            pieces = []
            for p in _ring_pieces(line, att):
                if p.is_face:
                    pieces.extend(_split_turns(Piece(p.owner, True, _clean(p.coords)), cfg))
                else:
                    pieces.append(p)
            rings.append(pieces)
    return rings
