"""Pose-graph SLAM from scans and odometry alone (never from BIM-localizer poses, whose errors
the map would inherit): keyframes, odometry edges, scan-to-submap edges, verified loop closures
with a Cauchy kernel, optimised by GTSAM's Levenberg-Marquardt. After each optimisation every
accepted loop is checked against the optimised graph: a loop whose measurement the rest of the
map disagrees with (its residual) is removed and the graph optimised again."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bimloc.core import se2
from bimloc.mapping import degeneracy, loops
from bimloc.mapping.config import MatchConfig, SlamConfig
from bimloc.mapping.scanmatch import Match, Reference, correlative, icp, match, voxel_filter
from bimloc.mapping.scans import ScanSequence


@dataclass(frozen=True, eq=False)  # identity: one edge of the graph
class LoopEdge:
    """A verified loop closure: keyframe ``k`` seen from ``j``."""

    j: int
    k: int
    pose: np.ndarray  # (3,) measured pose of k in j's frame (x, y in m, yaw in rad)
    information: np.ndarray  # (3, 3) reference-frame (x, y, yaw) information of the match
    factor: Any  # its GTSAM factor (robust)


@dataclass(frozen=True)
class LoopResidual:
    """How far the optimised map is from one loop's measurement, counted only along the
    directions the loop constrains (a loop that left a corridor's axis to the graph has no
    residual along it)."""

    j: int
    k: int
    translation: float  # m
    rotation: float  # rad
    accepted: bool  # False: removed from the graph for this residual

    def as_dict(self) -> dict:
        return {
            "from": self.j,
            "to": self.k,
            "residual_m": round(self.translation, 4),
            "residual_deg": round(float(np.degrees(self.rotation)), 3),
            "accepted": self.accepted,
        }


@dataclass
class SlamResult:
    keyframes: np.ndarray  # indices of the keyframes in the input sequence
    scans: ScanSequence  # the keyframes' scans
    poses: np.ndarray  # (K, 3) optimised keyframe poses in the map frame (first = origin)
    loops: list[tuple[int, int]] = field(default_factory=list)  # accepted loop edges (j, k)
    # every loop edge that entered the graph, with its residual after the last optimisation
    loop_residuals: list[LoopResidual] = field(default_factory=list)
    loop_attempts: int = 0
    local_failures: int = 0  # keyframes where scan matching failed and odometry alone was used
    degenerate: int = 0  # local matches that left a translation direction to odometry
    # of the failures, degenerate matches refused because pinning their weak direction turned them
    pin_turned: int = 0

    def world_points(self) -> tuple[np.ndarray, np.ndarray]:
        """All returns in the map frame and the keyframe index of each."""
        out, owner = [], []
        for k, pose in enumerate(self.poses):
            p = se2.from_frame(pose, self.scans.points(k))
            out.append(p)
            owner.append(np.full(len(p), k))
        return np.concatenate(out), np.concatenate(owner)


def _noise_from_information(info: np.ndarray, rel: np.ndarray, scale: float):
    import gtsam

    # ICP linearises additive (x, y, yaw) in the reference frame; GTSAM's Pose2 tangent is the
    # body frame of the measurement: rotate the translation block.
    c, s = np.cos(rel[2]), np.sin(rel[2])
    A = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    Hb = A.T @ info @ A / scale**2
    Hb = 0.5 * (Hb + Hb.T) + 1e-6 * np.eye(3)
    return gtsam.noiseModel.Gaussian.Information(Hb)


def _odom_noise(rel: np.ndarray, cfg: SlamConfig):
    import gtsam

    d = float(np.hypot(rel[0], rel[1]))
    sx, sy, st = cfg.odom_sigma
    a, b = cfg.odom_rate
    return gtsam.noiseModel.Diagonal.Sigmas(
        np.array([sx + a * d, sy + a * d, st + b * abs(rel[2]) + 0.02 * d])
    )


class Mapper:
    """The pose graph as it is built, keyframe by keyframe (:func:`run_slam` drives it):
    ``local(k)`` adds keyframe k, ``loop(k)`` tries to close a loop there, ``add_loop`` puts a
    loop edge ``(j, k, pose, information)`` in the graph, ``optimise`` solves and checks loops."""

    def __init__(self, keys: ScanSequence, cfg: SlamConfig, mcfg: MatchConfig, origin: np.ndarray) -> None:
        import gtsam

        self.gtsam = gtsam
        self.cfg, self.mcfg = cfg, mcfg
        self.seq = keys
        self.pts = [voxel_filter(keys.points(k, cfg.max_range), cfg.voxel) for k in range(len(keys))]
        self.poses = np.zeros((len(keys), 3))
        self.poses[0] = origin
        self.graph = gtsam.NonlinearFactorGraph()
        self.graph.add(
            gtsam.PriorFactorPose2(
                0, gtsam.Pose2(*origin), gtsam.noiseModel.Diagonal.Sigmas(np.full(3, 1e-4))
            )
        )
        self.result = SlamResult(np.zeros(0, int), keys, self.poses)
        self.pending: list[tuple] = []  # verified loop matches waiting for one that agrees
        self.loop_edges: list[LoopEdge] = []  # in the graph, besides self.graph's chain
        self.rejected: list[LoopEdge] = []  # removed for their residual
        self.last_loop = 0

    def cloud(self, ks: range, frame: np.ndarray) -> np.ndarray:
        pts = [se2.from_frame(se2.between(frame, self.poses[j]), self.pts[j]) for j in ks]
        return np.concatenate(pts) if pts else np.zeros((0, 2))

    def between_factor(self, a: int, b: int, rel: np.ndarray, noise) -> None:
        self.graph.add(self.gtsam.BetweenFactorPose2(a, b, self.gtsam.Pose2(*rel), noise))

    def local(self, k: int) -> None:
        """Odometry edge k-1 -> k, and a scan-to-submap edge where matching is trustworthy:
        good fit, consistent with odometry's motion to within a gate that leaves rotation to the
        scans, and no confident information along directions the scans do not fix."""
        cfg = self.cfg
        odo = se2.between(self.seq.odom[k - 1], self.seq.odom[k])
        self.between_factor(k - 1, k, odo, _odom_noise(odo, cfg))
        ref_pts = self.cloud(self._submap(k), self.poses[k - 1])
        rel = odo
        m = None
        src = self.pts[k]
        if len(ref_pts) >= 10 and len(src) >= 10:
            ref = Reference.build(ref_pts, voxel=cfg.voxel)
            m = self._local_match(ref, src, odo)
        weak = np.zeros((0, 2)) if m is None else self._weak(m)
        if m is not None:  # a big correction along a weak direction is a slide: odometry there
            weak = weak[np.abs(weak @ (odo[:2] - m.pose[:2])) > self._prior_sigma(odo)]
        if m is not None and len(weak):
            self.result.degenerate += 1
            free = m.pose
            m = icp(src, ref, odo, self.mcfg, (odo, degeneracy.pin(weak, cfg.pin_sigma)))
            if not m.consistent(self.mcfg):
                m = None
            elif degeneracy.heading_follows_pin(free, m.pose, m.information, weak, cfg.pin_heading_sigmas):
                self.result.pin_turned += 1
                m = None
        if m is None:
            self.result.local_failures += 1
        else:
            rel = m.pose
            info = degeneracy.without(m.information, weak)
            self.between_factor(k - 1, k, rel, _noise_from_information(info, rel, 1.0))
        self.poses[k] = se2.compose(self.poses[k - 1], rel)

    def _submap(self, k: int) -> range:
        """The keyframes before k that cover at least ``submap`` keyframes and ``submap_length``
        metres of path: turning on the spot, the last few keyframes all stand at one point and
        see little (a dead end's walls at arm's length), so the approach is kept in view."""
        cfg = self.cfg
        start, path = k - 1, 0.0
        while (
            start > 0 and k - start < cfg.submap_max and (k - start < cfg.submap or path < cfg.submap_length)
        ):
            path += float(np.hypot(*(self.poses[start, :2] - self.poses[start - 1, :2])))
            start -= 1
        return range(start, k)

    def _weak(self, m: Match) -> np.ndarray:
        return degeneracy.weak_directions(
            m.information, m.support, self.cfg.degenerate_sigma, self.cfg.degenerate_support
        )

    def _prior_sigma(self, odo: np.ndarray) -> float:
        a, b = self.cfg.local_prior
        return a + b * float(np.hypot(odo[0], odo[1]))

    def _local_match(self, ref: Reference, src: np.ndarray, odo: np.ndarray) -> Match | None:
        """ICP from odometry; unless most of its points sit on line-like reference, a
        correlative search whose angular window grows with the turn (odometry's rotation is at
        its worst on the spot), then ICP again, and the one more of whose points sit on
        line-like reference wins. Either must be consistent (its points on the reference) and
        plausible; a low line-like share alone is no failure (clutter, range noise)."""
        cfg, mcfg = self.cfg, self.mcfg
        prior = (odo, np.eye(2) / self._prior_sigma(odo) ** 2)
        m = icp(src, ref, odo, mcfg, prior)
        if m.good(mcfg) and self._plausible(m.pose, odo):
            return m
        lin, ang = cfg.local_search
        ang = ang + cfg.local_gate[3] * abs(odo[2])
        start, _ = correlative(src, ref.points, odo, lin, ang, mcfg)
        ok = [
            x
            for x in (icp(src, ref, start, mcfg, prior), m)
            if x.consistent(mcfg) and self._plausible(x.pose, odo)
        ]
        return max(ok, key=lambda x: (x.inlier_ratio, -x.rmse)) if ok else None

    def _plausible(self, pose: np.ndarray, odo: np.ndarray) -> bool:
        """A local match may correct odometry by a share of the motion plus a floor, never
        more: a 15 cm step does not become a metre along a corridor, nor a quarter turn."""
        t0, r0, t_rate, r_rate = self.cfg.local_gate
        d = float(np.hypot(odo[0], odo[1]))
        e = se2.between(odo, pose)
        return bool(np.hypot(e[0], e[1]) <= t0 + t_rate * d and abs(e[2]) <= r0 + r_rate * abs(odo[2]))

    def loop(self, k: int) -> bool:
        """Try to close a loop at keyframe k. A verified match waits until a second one agrees
        with it through the local trajectory (a corridor can fool one match, rarely two)."""
        cfg = self.cfg
        if k < cfg.loop_gap:
            return False
        steps = np.hypot(*np.diff(self.poses[self.last_loop : k + 1, :2], axis=0).T).sum()
        radius = cfg.loop_radius + cfg.loop_drift * steps
        d = np.hypot(*(self.poses[: k - cfg.loop_gap, :2] - self.poses[k, :2]).T)
        # turning on the spot makes keyframes without path: a "loop" across a U-turn matches
        # two scans looking opposite ways, which the local chain already joins far better
        path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.poses[: k + 1, :2], axis=0).T))])
        d[path[k] - path[: len(d)] < cfg.loop_min_path] = np.inf
        if not len(d) or d.min() > radius:
            return False
        j = int(np.argmin(d))
        self.result.loop_attempts += 1
        w = cfg.loop_window
        seen = self._seen(range(max(0, j - w), min(k - cfg.loop_gap, j + w + 1)), j)
        if len(seen.points) < 30:
            return False
        init = se2.between(self.poses[j], self.poses[k])
        near = range(max(0, k - 2), k + 1)
        # a face is evidence only to a sensor on the side it was seen from (the far face of a
        # wall is not the near face's extension): the faces the revisit's sensors could see
        # from where the graph puts them, then again from where the match puts them
        ref = seen.reference(loops.facing(seen, se2.from_frame(init, self._sensors(near, k))))
        src = self.cloud(near, self.poses[k])
        lin = min(max(cfg.loop_search[0], radius - cfg.loop_radius + cfg.loop_search[0]), cfg.loop_max_search)
        if len(ref.points) < 30:
            return False
        m = match(src, ref, init, self.mcfg, lin, cfg.loop_search[1])
        if not self._loop_fit(m):
            return False
        ref = seen.reference(loops.facing(seen, se2.from_frame(m.pose, self._sensors(near, k))))
        if len(ref.points) < 30:
            return False
        m = icp(src, ref, m.pose, self.mcfg)
        if not self._loop_fit(m):
            return False
        # along a direction few points pin (a corridor's axis) the match slides to whatever
        # lines up, and two such matches agree with each other: that direction stays the graph's
        weak = self._weak(m)
        if len(weak) > 1:
            return False
        pose, info = m.pose, m.information
        if len(weak):
            m = icp(src, ref, init, self.mcfg, (init, degeneracy.pin(weak, cfg.pin_sigma)))
            if m.inlier_ratio < cfg.loop_min_inlier_ratio or m.rmse > cfg.loop_max_rmse:
                return False
            pose, info = m.pose, degeneracy.without(m.information, weak)
        cand = (j, k, pose, info)
        self.pending = [c for c in self.pending if k - c[1] <= cfg.loop_pending]
        agree = [c for c in self.pending if self._agree(c, cand)]
        self.pending.append(cand)
        if not agree:
            return False
        for c in [*agree, cand]:
            if (c[0], c[1]) not in self.result.loops:
                self.add_loop(c)
        self.pending = [c for c in self.pending if (c[0], c[1]) not in self.result.loops]
        self.last_loop = k
        return True

    def _loop_fit(self, m: Match) -> bool:
        cfg = self.cfg
        eig = np.linalg.eigvalsh(m.information) if np.isfinite(m.information).all() else np.zeros(3)
        return bool(
            m.inlier_ratio >= cfg.loop_min_inlier_ratio
            and m.rmse <= cfg.loop_max_rmse
            and eig.min() > cfg.loop_min_information
        )

    def _sensors(self, ks: range, frame: int) -> np.ndarray:
        return loops.sensors(self.poses[list(ks)], self.poses[frame], self.seq.laser)

    def _seen(self, ks: range, frame: int) -> loops.SeenCloud:
        """Keyframes ``ks`` in keyframe ``frame``'s frame, with the side each face was seen from."""
        scans = [self.cloud(range(i, i + 1), self.poses[frame]) for i in ks]
        return loops.seen_cloud(scans, self._sensors(ks, frame), self.cfg.voxel)

    def _agree(self, a: tuple, b: tuple) -> bool:
        """Loops a (j1 -> k1) and b (j2 -> k2) close the cycle j1 k1 k2 j2 with the local
        trajectory between j1 and j2 and between k1 and k2 (both locally accurate)."""
        j1, k1, L1, _ = a
        j2, k2, L2, _ = b
        A = se2.between(self.poses[j1], self.poses[j2])
        B = se2.between(self.poses[k1], self.poses[k2])
        e = se2.between(se2.compose(L1, B), se2.compose(A, L2))
        return bool(np.hypot(e[0], e[1]) <= self.cfg.loop_agree[0] and abs(e[2]) <= self.cfg.loop_agree[1])

    def add_loop(self, c: tuple) -> None:
        """Add loop edge ``c = (j, k, pose, information)``: pose of k in j's frame (m, rad) with
        the match's reference-frame information, under a Cauchy kernel."""
        g = self.gtsam
        j, k, pose, info = c
        base = _noise_from_information(info, pose, self.cfg.loop_sigma_scale)
        robust = g.noiseModel.Robust.Create(g.noiseModel.mEstimator.Cauchy.Create(self.cfg.loop_kernel), base)
        factor = g.BetweenFactorPose2(j, k, g.Pose2(*pose), robust)
        self.loop_edges.append(LoopEdge(j, k, np.asarray(pose, float), np.asarray(info, float), factor))
        self.result.loops.append((j, k))

    def _solve(self, upto: int) -> None:
        g = self.gtsam
        graph = g.NonlinearFactorGraph()
        graph.push_back(self.graph)
        for e in self.loop_edges:
            if e.k <= upto:
                graph.add(e.factor)
        values = g.Values()
        for i in range(upto + 1):
            values.insert(i, g.Pose2(*self.poses[i]))
        params = g.LevenbergMarquardtParams()
        params.setMaxIterations(50)
        out = g.LevenbergMarquardtOptimizer(graph, values, params).optimize()
        for i in range(upto + 1):
            p = out.atPose2(i)
            self.poses[i] = (p.x(), p.y(), p.theta())

    def residual(self, e: LoopEdge) -> tuple[float, float]:
        """(m, rad) between the loop's measurement and the optimised poses of its ends."""
        return loop_residual(se2.between(self.poses[e.j], self.poses[e.k]), e.pose, e.information)

    def optimise(self, upto: int) -> None:
        """Optimise, then remove the loop the optimised map disagrees with most if it is over
        ``loop_max_residual``, and optimise again, until every remaining loop agrees. The Cauchy
        kernel only down-weights a wrong loop; a few that agree with each other still bend the
        map, and their residual is where it shows."""
        t_max, r_max = self.cfg.loop_max_residual
        while True:
            self._solve(upto)
            worst, score = None, 1.0
            for e in self.loop_edges:
                if e.k <= upto:
                    t, r = self.residual(e)
                    if max(t / t_max, r / r_max) > score:
                        worst, score = e, max(t / t_max, r / r_max)
            if worst is None:
                return
            self.loop_edges.remove(worst)
            self.rejected.append(worst)
            self.result.loops.remove((worst.j, worst.k))

    def residuals(self) -> list[LoopResidual]:
        return [
            LoopResidual(e.j, e.k, *self.residual(e), accepted)
            for accepted, edges in ((True, self.loop_edges), (False, self.rejected))
            for e in edges
        ]


def loop_residual(estimate: np.ndarray, measured: np.ndarray, information: np.ndarray) -> tuple[float, float]:
    """Residual of a relative-pose measurement (reference frame, additive x, y, yaw as the scan
    matcher linearises it) against the ``estimate``: translation (m) along the directions the
    measurement's ``information`` constrains, and rotation (rad)."""
    d = np.asarray(estimate, float) - np.asarray(measured, float)
    d[2] = se2.wrap(d[2])
    H = 0.5 * (information[:2, :2] + information[:2, :2].T)
    w, v = np.linalg.eigh(H)
    keep = w > 1e-6 * max(float(w.max()), 1e-12)
    return float(np.hypot.reduce(v[:, keep].T @ d[:2])) if keep.any() else 0.0, float(abs(d[2]))


def run_slam(
    seq: ScanSequence,
    cfg: SlamConfig | None = None,
    mcfg: MatchConfig | None = None,
    origin: np.ndarray | None = None,
) -> SlamResult:
    """Map a recording. The map frame is the first keyframe's pose = ``origin`` (default 0)."""
    cfg = cfg or SlamConfig()
    mcfg = mcfg or MatchConfig()
    kf = seq.keyframes(cfg.min_move, cfg.min_turn)
    b = Mapper(seq.subset(kf), cfg, mcfg, np.zeros(3) if origin is None else np.asarray(origin, float))
    for k in range(1, len(kf)):
        b.local(k)
        if k % cfg.loop_every == 0 and b.loop(k):
            b.optimise(k)
    if len(kf) > 1:
        b.optimise(len(kf) - 1)
    b.result.keyframes = kf
    b.result.poses = b.poses
    b.result.loop_residuals = b.residuals()
    return b.result
