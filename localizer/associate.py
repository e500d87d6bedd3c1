"""Map -> sensor association with explicit feature ids. Precision over recall: a detection that
fits two different map features is refused, not guessed.

Walls are gated on the normal angle, the distance and the overlap of the measured segment with
the visible part of the map face; corners and column vertices on position and on the direction
of the two faces meeting there. A face whose offset the horizon has estimated (it stands
elsewhere as built) is expected where it stands, not where the model draws it, and a segment up
to ``displaced_gate`` from a face may still be that face standing elsewhere, when no other face
explains it as well (the ambiguity test).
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
    cov: np.ndarray  # its 2x2 covariance (from the fit)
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


@dataclass(frozen=True)
class _Walls:
    """The visible walls seen from one pose, as arrays (computed once per detection)."""

    walls: list[VisibleWall]
    rho: np.ndarray  # (w,) predicted distances (m)
    alpha: np.ndarray  # (w,) predicted normal angles, base frame (rad)
    normal: np.ndarray  # (w, 2) world unit normals pointing away from the robot

    line: np.ndarray  # (w,) n . a of each face as expected (at its offset)

    @classmethod
    def seen_from(cls, pose: np.ndarray, walls: list[VisibleWall], offsets: Mapping[str, float]) -> _Walls:
        shifted_ends = [shifted(w.a, w.b, offsets.get(w.feature.iri, 0.0)) for w in walls]
        preds = [wall_prediction(pose, a, b) for a, b in shifted_ends]
        normal = np.array([p[2] for p in preds]).reshape(-1, 2)
        return cls(
            walls,
            np.array([p[0] for p in preds]),
            np.array([p[1] for p in preds]),
            normal,
            np.array([n @ a for n, (a, _) in zip(normal, shifted_ends, strict=True)]),
        )


def shifted(a: np.ndarray, b: np.ndarray, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """The face a-b moved ``offset`` metres along its normal perp(b - a) (factors.py's sign)."""
    d = b - a
    n0 = np.array([-d[1], d[0]]) / np.hypot(*d)
    return a + offset * n0, b + offset * n0


def _wall_candidates(
    seg: Segment, pose: np.ndarray, walls: _Walls, cfg: AssociateConfig, heading_var: float = np.inf
):
    """(cost, overlap, line offset, normal, wall) of each visible wall the segment could be
    (``heading_var``: the pose's heading variance plus the map's angle variance, rad^2)."""
    dr = seg.rho - walls.rho
    da = np.mod(seg.alpha - walls.alpha + np.pi, 2 * np.pi) - np.pi
    ends = se2.from_frame(pose, np.stack([seg.p1, seg.p2]))
    out = []
    gate = max(cfg.distance_gate, cfg.displaced_gate)
    angle_gate = min(cfg.angle_gate, cfg.angle_gate_sigmas * np.sqrt(heading_var + seg.cov[1, 1]))
    for i in np.flatnonzero((np.abs(dr) <= gate) & (np.abs(da) <= angle_gate)):
        w, n = walls.walls[i], walls.normal[i]
        u = (w.b - w.a) / np.hypot(*(w.b - w.a))
        s = np.sort((ends - w.a) @ u)
        lo, hi = max(s[0], w.s0 - cfg.overlap_tolerance), min(s[1], w.s1 + cfg.overlap_tolerance)
        if hi - lo < cfg.min_overlap * (s[1] - s[0]):
            continue
        cost = float((dr[i] / cfg.distance_gate) ** 2 + (da[i] / cfg.angle_gate) ** 2)
        out.append((cost, hi - lo, float(walls.line[i]), n, w))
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
) -> list[Association]:
    """Segments -> the wall face each one matches (at its ``offsets``: face IRI -> m), within
    the angle gate ``heading_var`` (rad^2: the pose's heading and the map's angle) allows."""
    by_face: dict[tuple[str, int], tuple[float, Association]] = {}
    walls = _Walls.seen_from(pose, pred.walls, offsets or {})
    for seg in feats.segments:
        if seg.length < min_length:
            continue  # shorter segments may be doors, furniture, people: not trusted as walls
        cands = _wall_candidates(seg, pose, walls, cfg, heading_var)

        def same(c1, c2) -> bool:
            return abs(c1[2] - c2[2]) < cfg.same_line_distance and abs(c1[3] @ c2[3]) > 0.999

        best = _pick(cands, cfg, same)
        if best is None:
            continue
        # among collinear faces, the one the segment overlaps most carries the id
        group = [c for c in cands if same(best, c)]
        _, _, _, _, w = max(group, key=lambda c: c[1])
        key = (w.feature.iri, id(w))
        assoc = Association(
            w.feature,
            "wall",
            np.array([seg.rho, seg.alpha]),
            seg.cov,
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
) -> list[Association]:
    """Every detection that matches exactly one visible, perceivable, non-glass map feature."""
    return associate_walls(feats, pose, pred, min_length, cfg, offsets, heading_var) + associate_points(
        feats, pose, pred, min_length, cfg
    )
