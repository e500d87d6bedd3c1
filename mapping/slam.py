"""Pose-graph SLAM from scans and odometry alone (never from BIM-localizer poses, whose errors
the map would inherit): keyframes, odometry edges, scan-to-submap edges, verified loop closures
with a Cauchy kernel, optimised by GTSAM's Levenberg-Marquardt."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bimloc.core import se2
from bimloc.mapping.config import MatchConfig, SlamConfig
from bimloc.mapping.scanmatch import Reference, match, voxel_filter
from bimloc.mapping.scans import ScanSequence


@dataclass
class SlamResult:
    keyframes: np.ndarray  # indices of the keyframes in the input sequence
    scans: ScanSequence  # the keyframes' scans
    poses: np.ndarray  # (K, 3) optimised keyframe poses in the map frame (first = origin)
    loops: list[tuple[int, int]] = field(default_factory=list)  # accepted loop edges (j, k)
    loop_attempts: int = 0
    local_failures: int = 0  # keyframes where scan matching failed and odometry alone was used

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


class _Builder:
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
        self.last_loop = 0

    def cloud(self, ks: range, frame: np.ndarray) -> np.ndarray:
        pts = [se2.from_frame(se2.between(frame, self.poses[j]), self.pts[j]) for j in ks]
        return np.concatenate(pts) if pts else np.zeros((0, 2))

    def between_factor(self, a: int, b: int, rel: np.ndarray, noise) -> None:
        self.graph.add(self.gtsam.BetweenFactorPose2(a, b, self.gtsam.Pose2(*rel), noise))

    def local(self, k: int) -> None:
        cfg = self.cfg
        odo = se2.between(self.seq.odom[k - 1], self.seq.odom[k])
        self.between_factor(k - 1, k, odo, _odom_noise(odo, cfg))
        ref_pts = self.cloud(range(max(0, k - cfg.submap), k), self.poses[k - 1])
        rel = odo
        if len(ref_pts) >= 10 and len(self.pts[k]) >= 10:
            ref = Reference.build(ref_pts, voxel=cfg.voxel)
            m = match(self.pts[k], ref, odo, self.mcfg, *cfg.local_search)
            if m.good(self.mcfg):
                rel = m.pose
                self.between_factor(k - 1, k, rel, _noise_from_information(m.information, rel, 1.0))
            else:
                self.result.local_failures += 1
        else:
            self.result.local_failures += 1
        self.poses[k] = se2.compose(self.poses[k - 1], rel)

    def loop(self, k: int) -> bool:
        """Try to close a loop at keyframe k. A verified match waits until a second one agrees
        with it through the local trajectory (a corridor can fool one match, rarely two)."""
        cfg = self.cfg
        if k < cfg.loop_gap:
            return False
        steps = np.hypot(*np.diff(self.poses[self.last_loop : k + 1, :2], axis=0).T).sum()
        radius = cfg.loop_radius + cfg.loop_drift * steps
        d = np.hypot(*(self.poses[: k - cfg.loop_gap, :2] - self.poses[k, :2]).T)
        if not len(d) or d.min() > radius:
            return False
        j = int(np.argmin(d))
        self.result.loop_attempts += 1
        w = cfg.loop_window
        ref_pts = self.cloud(range(max(0, j - w), min(k - cfg.loop_gap, j + w + 1)), self.poses[j])
        if len(ref_pts) < 30:
            return False
        ref = Reference.build(ref_pts, voxel=cfg.voxel)
        init = se2.between(self.poses[j], self.poses[k])
        src = self.cloud(range(max(0, k - 2), k + 1), self.poses[k])
        lin = min(max(cfg.loop_search[0], radius - cfg.loop_radius + cfg.loop_search[0]), cfg.loop_max_search)
        m = match(src, ref, init, self.mcfg, lin, cfg.loop_search[1])
        eig = np.linalg.eigvalsh(m.information) if np.isfinite(m.information).all() else np.zeros(3)
        if (
            m.inlier_ratio < cfg.loop_min_inlier_ratio
            or m.rmse > cfg.loop_max_rmse
            or eig.min() <= cfg.loop_min_information
        ):
            return False
        cand = (j, k, m.pose, m.information)
        self.pending = [c for c in self.pending if k - c[1] <= cfg.loop_pending]
        agree = [c for c in self.pending if self._agree(c, cand)]
        self.pending.append(cand)
        if not agree:
            return False
        for c in [*agree, cand]:
            if (c[0], c[1]) not in self.result.loops:
                self._add_loop(c)
        self.pending = [c for c in self.pending if (c[0], c[1]) not in self.result.loops]
        self.last_loop = k
        return True

    def _agree(self, a: tuple, b: tuple) -> bool:
        """Loops a (j1 -> k1) and b (j2 -> k2) close the cycle j1 k1 k2 j2 with the local
        trajectory between j1 and j2 and between k1 and k2 (both locally accurate)."""
        j1, k1, L1, _ = a
        j2, k2, L2, _ = b
        A = se2.between(self.poses[j1], self.poses[j2])
        B = se2.between(self.poses[k1], self.poses[k2])
        e = se2.between(se2.compose(L1, B), se2.compose(A, L2))
        return bool(np.hypot(e[0], e[1]) <= self.cfg.loop_agree[0] and abs(e[2]) <= self.cfg.loop_agree[1])

    def _add_loop(self, c: tuple) -> None:
        g = self.gtsam
        j, k, pose, info = c
        base = _noise_from_information(info, pose, self.cfg.loop_sigma_scale)
        robust = g.noiseModel.Robust.Create(g.noiseModel.mEstimator.Cauchy.Create(self.cfg.loop_kernel), base)
        self.between_factor(j, k, pose, robust)
        self.result.loops.append((j, k))

    def optimise(self, upto: int) -> None:
        g = self.gtsam
        values = g.Values()
        for i in range(upto + 1):
            values.insert(i, g.Pose2(*self.poses[i]))
        params = g.LevenbergMarquardtParams()
        params.setMaxIterations(50)
        out = g.LevenbergMarquardtOptimizer(self.graph, values, params).optimize()
        for i in range(upto + 1):
            p = out.atPose2(i)
            self.poses[i] = (p.x(), p.y(), p.theta())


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
    b = _Builder(seq.subset(kf), cfg, mcfg, np.zeros(3) if origin is None else np.asarray(origin, float))
    for k in range(1, len(kf)):
        b.local(k)
        if k % cfg.loop_every == 0 and b.loop(k):
            b.optimise(k)
    if len(kf) > 1:
        b.optimise(len(kf) - 1)
    b.result.keyframes = kf
    b.result.poses = b.poses
    return b.result
