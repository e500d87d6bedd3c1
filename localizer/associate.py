"""Map -> sensor association with explicit feature ids. Precision over recall: a detection that
fits two different map features is refused, not guessed.

Walls are gated on the normal angle, the distance and the overlap of the measured segment with
the visible part of the map face; corners and column vertices on position and on the direction
of the two faces meeting there. A face whose offset the horizon has estimated (it stands
elsewhere as built) is expected where it stands, not where the model draws it, and a segment up
to ``displaced_gate`` from a face may still be that face standing elsewhere, when no other face
explains it as well (the ambiguity test).

A face's direction is known only as well as its ends: if each end stands within ``tolerance``
(m) of the model, the face may be turned by up to ``sqrt(2) tolerance / length``. A long wall
fixes the heading to a fraction of a degree, a 1.2 m face (a cabinet, a door-split stub, a
traced fragment) to about a degree; counted as the long wall's, one short face turns a heading
the odometry knew. So with a ``tolerance`` (``associate.face_turn`` passes the map's distance
sigma) each wall association's angle variance carries ``2 tolerance^2 / length^2`` beside the
fit's (its weight in the factor graph; the gate stays what the pose explains).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from bimloc.core import se2
from bimloc.localizer.config import AssociateConfig
from bimloc.localizer.extract import LShape, ScanFeatures, Segment
from bimloc.localizer.predict import Prediction, VisiblePoint, VisibleWall
from bimloc.query.features import MapFeature


@dataclass(frozen=True, slots=True)
class Association:
    feature: MapFeature
    kind: str  # "wall" (distance, angle) | "corner" / "column" (range, bearing)
    z: np.ndarray  # measurement in the base frame: (rho, alpha) or (range, bearing)
    cov: np.ndarray  # its 2x2 covariance: the fit's, a wall's angle plus its face's turn (face_turn_var)
    target: np.ndarray  # map geometry in the world: wall (2, 2) endpoints, point (2,)
    landmark: str  # id of the map object's variable / face
    detected: np.ndarray  # what the scan showed, base frame: segment (2, 2) or point (1, 2)
    faces: tuple[tuple[str, np.ndarray, str], ...] = ()  # a corner's wall faces (VisiblePoint.faces)


def wall_prediction(pose: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(rho, alpha) of the map line a-b seen from ``pose``, rho >= 0, and its world unit normal
    pointing away from the robot. This is the paper's Appendix eqs. 3-6 with the typos fixed:
    the line's points are taken into the robot frame with R(-theta), not R(theta)."""
    d = b - a
    n = np.array([-d[1], d[0]]) / np.hypot(*d)
    rho = float(n @ (a - pose[:2]))
    if rho < 0:
        n, rho = -n, -rho
    return rho, float(se2.wrap(np.arctan2(n[1], n[0]) - pose[2])), n


def face_turn_var(a: np.ndarray, b: np.ndarray, tolerance: float) -> float | np.ndarray:
    """Variance (rad^2) of the direction of the face a-b whose two ends each stand within
    ``tolerance`` (m, one sigma, independently) of the model: the difference of the two end
    errors across the face, over its length. ``a``, ``b``: (2,) for one face, (n, 2) for many."""
    d = np.asarray(b) - np.asarray(a)
    var = 2.0 * tolerance**2 / np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-9) ** 2
    return float(var) if var.ndim == 0 else var


@dataclass(frozen=True)
class _Walls:
    """The visible walls seen from one pose, as arrays (computed once per detection)."""

    walls: list[VisibleWall]
    rho: np.ndarray  # (w,) predicted distances (m)
    alpha: np.ndarray  # (w,) predicted normal angles, base frame (rad)
    normal: np.ndarray  # (w, 2) world unit normals pointing away from the robot

    line: np.ndarray  # (w,) n . a of each face as expected (at its offset)
    a: np.ndarray  # (w, 2) each face's first end as the model draws it (world, m)
    u: np.ndarray  # (w, 2) unit direction a -> b
    s0: np.ndarray  # (w,) visible interval along a -> b (m)
    s1: np.ndarray
    turn: np.ndarray  # (w,) variance of each face's direction from its ends' tolerance (rad^2)

    @classmethod
    def seen_from(
        cls, pose: np.ndarray, walls: list[VisibleWall], offsets: Mapping[str, float], tolerance: float = 0.0
    ) -> _Walls:
        """``wall_prediction`` of every face moved ``offsets`` metres along its normal
        perp(b - a) (factors.py's sign), all faces at once (the 2-vector products as stacked
        matmuls, which round as the single ones do); ``tolerance``: see ``face_turn_var``."""
        a = np.array([w.a for w in walls]).reshape(-1, 2)
        b = np.array([w.b for w in walls]).reshape(-1, 2)
        off = np.array([offsets.get(w.feature.iri, 0.0) for w in walls])
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        n0 = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
        sa, sb = a + off[:, None] * n0, b + off[:, None] * n0
        ds = sb - sa
        n = np.stack([-ds[:, 1], ds[:, 0]], axis=1) / np.hypot(ds[:, 0], ds[:, 1])[:, None]
        rho = np.matmul(n[:, None, :], (sa - pose[:2])[:, :, None])[:, 0, 0]
        neg = rho < 0
        n, rho = np.where(neg[:, None], -n, n), np.where(neg, -rho, rho)
        alpha = se2.wrap(np.arctan2(n[:, 1], n[:, 0]) - pose[2])
        line = np.matmul(n[:, None, :], sa[:, :, None])[:, 0, 0]
        s0 = np.array([w.s0 for w in walls], dtype=float)
        s1 = np.array([w.s1 for w in walls], dtype=float)
        turn = face_turn_var(a, b, tolerance)
        return cls(walls, rho, alpha, n, line, a, d / length[:, None], s0, s1, turn)


def _wall_candidates(
    segs: list[Segment], pose: np.ndarray, walls: _Walls, cfg: AssociateConfig, heading_var: float = np.inf
) -> list[list[tuple]]:
    """Per segment, (cost, overlap, line offset, normal, wall, the face's turn variance) of each
    visible wall it could be (``heading_var``: the pose's heading variance plus the map's angle
    variance, rad^2); every segment against every wall in one pass. The face's turn weighs the
    match, it does not widen the gate: the gate asks what the pose can explain, and a wider one
    takes clutter (precision over recall)."""
    out: list[list[tuple]] = [[] for _ in segs]
    if not segs or not walls.walls:
        return out
    seg_rho = np.array([seg.rho for seg in segs])
    seg_alpha = np.array([seg.alpha for seg in segs])
    seg_var = np.array([seg.cov[1, 1] for seg in segs])
    dr = seg_rho[:, None] - walls.rho[None, :]
    da = np.mod(seg_alpha[:, None] - walls.alpha[None, :] + np.pi, 2 * np.pi) - np.pi
    ends = se2.from_frame(pose, np.array([[seg.p1, seg.p2] for seg in segs]))  # (s, 2, 2)
    gate = max(cfg.distance_gate, cfg.displaced_gate)
    by_var = cfg.angle_gate_sigmas * np.sqrt(heading_var + seg_var)
    angle_gate = np.where(by_var < cfg.angle_gate, by_var, cfg.angle_gate)
    si, wi = np.nonzero((np.abs(dr) <= gate) & (np.abs(da) <= angle_gate[:, None]))
    s = np.matmul(ends[si] - walls.a[wi][:, None, :], walls.u[wi][:, :, None])[:, :, 0]
    first, last = np.minimum(s[:, 0], s[:, 1]), np.maximum(s[:, 0], s[:, 1])
    lo_w, hi_w = walls.s0[wi] - cfg.overlap_tolerance, walls.s1[wi] + cfg.overlap_tolerance
    lo, hi = np.where(lo_w > first, lo_w, first), np.where(hi_w < last, hi_w, last)
    keep = ~(hi - lo < cfg.min_overlap * (last - first))
    cost = (dr[si, wi] / cfg.distance_gate) ** 2 + (da[si, wi] / cfg.angle_gate) ** 2
    for j in np.flatnonzero(keep):
        i = wi[j]
        out[si[j]].append(
            (
                float(cost[j]),
                hi[j] - lo[j],
                float(walls.line[i]),
                walls.normal[i],
                walls.walls[i],
                float(walls.turn[i]),
            )
        )
    return out


def _pick(cands: list, cfg: AssociateConfig, same) -> object | None:
    """The best candidate, or None if a different one is nearly as good. Candidates that are
    'the same' as the best (one wall line split by doors) do not count as rivals."""
    if not cands:
        return None
    cands = sorted(cands, key=lambda c: c[0])
    best = cands[0]
    rivals = [c for c in cands[1:] if not same(best, c)]
    if rivals and rivals[0][0] < cfg.ambiguity_ratio * best[0] + 1e-3:
        return None
    return best


def associate_walls(
    feats: ScanFeatures,
    pose: np.ndarray,
    pred: Prediction,
    min_length: float,
    cfg: AssociateConfig,
    offsets: Mapping[str, float] | None = None,
    heading_var: float = np.inf,
    tolerance: float = 0.0,
) -> list[Association]:
    """Segments -> the wall face each one matches (at its ``offsets``: face IRI -> m), within
    the angle gate ``heading_var`` (rad^2: the pose's heading and the map's angle) allows;
    ``tolerance`` (m): how far a face's ends may stand from the model (its turn, see above)."""
    by_face: dict[tuple[str, int], tuple[float, Association]] = {}
    walls = _Walls.seen_from(pose, pred.walls, offsets or {}, tolerance)
    # shorter segments may be doors, furniture, people: not trusted as walls
    segs = [seg for seg in feats.segments if seg.length >= min_length]
    for seg, cands in zip(segs, _wall_candidates(segs, pose, walls, cfg, heading_var), strict=True):

        def same(c1, c2) -> bool:
            return abs(c1[2] - c2[2]) < cfg.same_line_distance and abs(c1[3] @ c2[3]) > 0.999

        best = _pick(cands, cfg, same)
        if best is None:
            continue
        # among collinear faces, the one the segment overlaps most carries the id
        group = [c for c in cands if same(best, c)]
        _, _, _, _, w, turn = max(group, key=lambda c: c[1])
        key = (w.feature.iri, id(w))
        assoc = Association(
            w.feature,
            "wall",
            np.array([seg.rho, seg.alpha]),
            seg.cov + np.diag([0.0, turn]),
            np.stack([w.a, w.b]),
            f"{w.feature.iri}",
            np.stack([seg.p1, seg.p2]),
        )
        if key not in by_face or by_face[key][0] < seg.length:
            by_face[key] = (seg.length, assoc)
    return [a for _, a in by_face.values()]


def _legs_match(ls: LShape, pose: np.ndarray, vp: VisiblePoint, cfg: AssociateConfig) -> bool:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    legs = ls.directions @ np.array([[c, s], [-s, c]])  # rotate to world
    dots = legs @ vp.legs.T  # (2 measured, 2 map)
    tol = np.cos(2 * cfg.angle_gate)
    return bool((dots[0, 0] > tol and dots[1, 1] > tol) or (dots[0, 1] > tol and dots[1, 0] > tol))


def associate_points(
    feats: ScanFeatures, pose: np.ndarray, pred: Prediction, min_length: float, cfg: AssociateConfig
) -> list[Association]:
    """L-shapes -> corners (legs long enough to be walls) or column vertices (legs no longer
    than the column's faces)."""
    out: list[Association] = []
    used: set[str] = set()
    for ls in feats.lshapes:
        world = se2.from_frame(pose, ls.point[None, :])[0]
        cands = []
        for vp in pred.points:
            d = float(np.hypot(*(world - vp.point)))
            if d > cfg.point_gate or not _legs_match(ls, pose, vp, cfg):
                continue
            if vp.feature.kind == "corner" and min(ls.lengths) < 0.5 * min_length:
                continue
            if vp.feature.kind == "column" and max(ls.lengths) > vp.leg_lengths.max() + cfg.overlap_tolerance:
                continue
            cands.append((d / cfg.point_gate, vp))
        best = _pick(cands, cfg, lambda c1, c2: False)
        if best is None or best[1].landmark in used:
            continue
        vp = best[1]
        used.add(vp.landmark)
        x, y = ls.point
        r = float(np.hypot(x, y))
        J = np.array([[x / r, y / r], [-y / r**2, x / r**2]])
        z = np.array([r, np.arctan2(y, x)])
        kind = "corner" if vp.feature.kind == "corner" else "column"
        out.append(
            Association(
                vp.feature, kind, z, J @ ls.cov @ J.T, vp.point, vp.landmark, ls.point[None, :], vp.faces
            )
        )
    return out


def associate(
    feats: ScanFeatures,
    pose: np.ndarray,
    pred: Prediction,
    min_length: float,
    cfg: AssociateConfig,
    offsets: Mapping[str, float] | None = None,
    heading_var: float = np.inf,
    tolerance: float = 0.0,
) -> list[Association]:
    """Every detection that matches exactly one visible, perceivable, non-glass map feature
    (``tolerance``: the map's as-built tolerance of a face's ends, m; see the module)."""
    walls = associate_walls(feats, pose, pred, min_length, cfg, offsets, heading_var, tolerance)
    return walls + associate_points(feats, pose, pred, min_length, cfg)
