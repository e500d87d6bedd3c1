"""The moving horizon: keyframe poses linked by odometry, their map measurements, and the map
points they saw, truncated to the last N map objects (the paper: N = 3).

What leaves the horizon is not forgotten: before keyframes are dropped, the factors that only
they touch are marginalised onto the oldest kept pose, which then carries them as a prior.

A wall face that misfits (``offset_after`` times) gets an offset variable (metres along its
normal) for the rest of the run, with a robust, near-L1 prior of the model's expected accuracy:
a wall that stands elsewhere is then corrected by its offset instead of pulling the estimate by
its displacement, and the offset says which element does not fit. Faces that fit get none (an
offset per face softens every wall: measured, the ring run went from 0.61 to 0.8-2.8 cm RMSE),
and the prior is not updated from the data (carrying the marginal over made the offsets
over-confident and let the whole map drift with the pose).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from bimloc import se2
from bimloc.localizer.associate import Association
from bimloc.localizer.config import HorizonConfig, NoiseConfig
from bimloc.localizer.factors import WallRows, point_factor, point_residual, pose_array, wall_factor


def X(i: int) -> int:
    return gtsam.symbol("x", i)


def L(i: int) -> int:
    return gtsam.symbol("l", i)


def O(i: int) -> int:  # noqa: E743 - the gtsam symbol letter
    return gtsam.symbol("o", i)


@dataclass
class Keyframe:
    index: int  # keyframe number (its variable is X(index))
    scan: int  # scan index in the bag
    stamp: float
    odom: np.ndarray  # odometry pose at this scan (odometry frame)
    estimate: np.ndarray  # current MAP estimate (storey frame)
    assocs: list[Association]
    inlier: list[bool] = field(default_factory=list)
    residual: list[float] = field(default_factory=list)  # whitened residual norm per association
    offset: list[float | None] = field(default_factory=list)  # the wall's estimated offset (m)


def odometry_noise(delta: np.ndarray, cfg: NoiseConfig) -> gtsam.noiseModel.Base:
    dist = float(np.hypot(delta[0], delta[1]))
    st = max(cfg.odom_floor, cfg.odom_translation * dist)
    sr = max(cfg.odom_floor, cfg.odom_rotation * dist + cfg.odom_rotation_per_rad * abs(float(delta[2])))
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([st, st, sr]))


class Horizon:
    def __init__(self, noise: NoiseConfig, cfg: HorizonConfig) -> None:
        self.noise, self.cfg = noise, cfg
        self.frames: list[Keyframe] = []
        self.prior: tuple[np.ndarray, np.ndarray] | None = None  # (pose, covariance) on frames[0]
        self.landmarks: dict[str, int] = {}
        self.points: dict[str, np.ndarray] = {}  # landmark -> map position (its prior mean)
        self.estimates: dict[str, np.ndarray] = {}
        self.walls: dict[str, int] = {}  # wall face -> offset variable number
        self.offset_estimates: dict[str, float] = {}  # wall face -> current estimate
        self.misfits: dict[str, int] = {}  # wall face -> keyframes where it did not fit
        self._next = 0
        self.odom_scale = 1.0  # calibrated odometry scale (see pipeline.Localizer._calibrate)
        self._wall_extra = np.array([noise.wall_map_distance, noise.wall_map_angle]) ** 2
        self._point_extra = np.array([noise.point_bearing, noise.point_range]) ** 2
        self._offset_prior = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(noise.wall_offset_k),
            gtsam.noiseModel.Isotropic.Sigma(1, noise.wall_offset),
        )

    # -- building -------------------------------------------------------------------------
    def add(
        self, scan: int, stamp: float, odom: np.ndarray, guess: np.ndarray, assocs: list[Association]
    ) -> Keyframe:
        kf = Keyframe(self._next, scan, stamp, odom.copy(), guess.copy(), assocs)
        self._next += 1
        if not self.frames:
            c = self.cfg
            self.prior = (
                guess.copy(),
                np.diag([c.initial_sigma_xy, c.initial_sigma_xy, c.initial_sigma_yaw]) ** 2,
            )
        self.frames.append(kf)
        for a in assocs:
            if a.kind != "wall" and a.landmark not in self.landmarks:
                self.landmarks[a.landmark] = len(self.landmarks)
                self.points[a.landmark] = np.asarray(a.target, dtype=float)
        return kf

    def suspect(self, kf: Keyframe) -> None:
        """Count each wall face's misfits (scored keyframe); a face that misfits
        ``offset_after`` times gets an offset variable from then on. Faces that fit keep none:
        an offset per face would soften every wall, and most of the model is right."""
        if self.cfg.wall_offsets == "off":
            return
        for a, r in zip(kf.assocs, kf.residual, strict=True):
            if a.kind != "wall" or a.landmark in self.walls:
                continue
            if self.cfg.wall_offsets == "all" or r > self.noise.inlier_chi:
                n = self.misfits.get(a.landmark, 0) + 1
                self.misfits[a.landmark] = n
                if self.cfg.wall_offsets == "all" or n >= self.cfg.offset_after:
                    self.walls[a.landmark] = len(self.walls)

    def keep_walls(self, other: Horizon) -> None:
        self.walls, self.offset_estimates, self.misfits = other.walls, other.offset_estimates, other.misfits

    def set_prior(self, pose: np.ndarray, cov: np.ndarray) -> None:
        self.prior = (pose.copy(), cov)

    def _measurement_factors(self, frames: list[Keyframe]) -> list[gtsam.NonlinearFactor]:
        """One wall factor for the whole horizon, one range-bearing factor per point."""
        out: list[gtsam.NonlinearFactor] = []
        walls = [(j, a) for j, kf in enumerate(frames) for a in kf.assocs if a.kind == "wall"]
        if walls:
            used = sorted({j for j, _ in walls})
            pos = {j: i for i, j in enumerate(used)}
            faces = sorted({a.landmark for _, a in walls if a.landmark in self.walls})
            col = {lm: i for i, lm in enumerate(faces)}
            rows = WallRows(
                [a for _, a in walls],
                self._wall_extra,
                self.noise.huber_k,
                [pos[j] for j, _ in walls],
                [col.get(a.landmark, -1) for _, a in walls],
            )
            okeys = [O(self.walls[lm]) for lm in faces]
            out.append(wall_factor([X(frames[j].index) for j in used], rows, okeys))
        for kf in frames:
            for a in kf.assocs:
                if a.kind != "wall":
                    lm = L(self.landmarks[a.landmark])
                    out.append(point_factor(X(kf.index), lm, a, self._point_extra, self.noise.huber_k))
        return out

    def _graph(
        self, frames: list[Keyframe], prior: tuple[np.ndarray, np.ndarray], own: bool = True
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        g.add(
            gtsam.PriorFactorPose2(
                X(frames[0].index), gtsam.Pose2(*prior[0]), gtsam.noiseModel.Gaussian.Covariance(prior[1])
            )
        )
        seen: set[str] = set()
        faces: set[str] = set()
        for i, kf in enumerate(frames):
            v.insert(X(kf.index), gtsam.Pose2(*kf.estimate))
            if i:
                prev = frames[i - 1]
                delta = se2.between(prev.odom, kf.odom) * np.array([self.odom_scale, self.odom_scale, 1.0])
                g.add(
                    gtsam.BetweenFactorPose2(
                        X(prev.index), X(kf.index), gtsam.Pose2(*delta), odometry_noise(delta, self.noise)
                    )
                )
            seen.update(a.landmark for a in kf.assocs if a.kind != "wall")
            faces.update(a.landmark for a in kf.assocs if a.landmark in self.walls)
        for f in self._measurement_factors(frames if own else frames[:-1]):
            g.add(f)
        sigma = gtsam.noiseModel.Isotropic.Sigma(2, self.noise.map_point)
        for lm in seen:
            key = L(self.landmarks[lm])
            g.add(gtsam.PriorFactorPoint2(key, self.points[lm], sigma))
            v.insert(key, self.estimates.get(lm, self.points[lm]))
        for lm in faces:
            key = O(self.walls[lm])
            g.add(gtsam.PriorFactorVector(key, np.zeros(1), self._offset_prior))
            v.insert(key, np.array([self.offset_estimates.get(lm, 0.0)]))
        return g, v

    # -- solving --------------------------------------------------------------------------
    def optimise(self) -> np.ndarray:
        """MAP estimate of the whole horizon (warm-started); returns the newest pose."""
        assert self.prior is not None
        g, v = self._graph(self.frames, self.prior)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.cfg.iterations)
        params.setRelativeErrorTol(1e-4)
        params.setAbsoluteErrorTol(1e-6)
        result = gtsam.LevenbergMarquardtOptimizer(g, v, params).optimize()
        for kf in self.frames:
            kf.estimate = pose_array(result.atPose2(X(kf.index)))
        for lm, j in self.landmarks.items():
            if result.exists(L(j)):
                self.estimates[lm] = np.asarray(result.atPoint2(L(j)))
        for lm, j in self.walls.items():
            if result.exists(O(j)):
                self.offset_estimates[lm] = float(result.atVector(O(j))[0])
        return self.frames[-1].estimate

    def offset(self, face: str) -> float | None:
        """The wall face's estimated offset (m, along its normal), if it has a variable."""
        return self.offset_estimates.get(face, 0.0) if face in self.walls else None

    def score(self, kf: Keyframe) -> None:
        """Whitened residual of each association at the current estimate, and whether the
        robust optimiser kept it (residual within ``inlier_chi``)."""
        extra_w, extra_p = self._wall_extra, self._point_extra
        kf.residual = [0.0] * len(kf.assocs)
        walls = [i for i, a in enumerate(kf.assocs) if a.kind == "wall"]
        if walls:
            faces = [kf.assocs[i].landmark for i in walls]
            offsets = np.array([self.offset_estimates.get(f, 0.0) for f in faces])
            ew, _, _ = WallRows(
                [kf.assocs[i] for i in walls], extra_w, self.noise.huber_k, wall=range(len(walls))
            ).whitened(kf.estimate, offsets)
            for i, r in zip(walls, np.hypot(ew[:, 0], ew[:, 1]), strict=True):
                kf.residual[i] = float(r)
        for i, a in enumerate(kf.assocs):
            if a.kind != "wall":
                point = self.estimates.get(a.landmark, self.points[a.landmark])
                e = point_residual(kf.estimate, point, a)
                cov = a.cov + np.diag(extra_p[::-1])
                kf.residual[i] = float(np.sqrt(e @ np.linalg.solve(cov, e)))
        kf.inlier = [r <= self.noise.inlier_chi for r in kf.residual]
        kf.offset = [self.offset(a.landmark) if a.kind == "wall" else None for a in kf.assocs]

    def truncate(self) -> list[Keyframe]:
        """Drop the oldest keyframes until the horizon holds at most N map objects (and at
        least ``min_poses`` keyframes, at most ``max_poses``). Returns the dropped ones."""
        n = len(self.frames)
        keep_from = 0
        seen: set[str] = set()
        for i in range(n - 1, -1, -1):
            seen |= {a.feature.element for a in self.frames[i].assocs}
            if len(seen) > self.cfg.objects:
                keep_from = i + 1
                break
        # drop in batches (each drop costs a marginalisation): the horizon may hold a few
        # keyframes beyond N objects until drop_batch of them can go at once
        if n > self.cfg.max_poses:
            keep_from = max(keep_from, n - self.cfg.max_poses + self.cfg.drop_batch - 1)
        elif keep_from < self.cfg.drop_batch:
            return []
        keep_from = min(keep_from, n - self.cfg.min_poses)
        if keep_from <= 0:
            return []
        dropped, kept = self.frames[:keep_from], self.frames[keep_from:]
        self.prior = self._marginal(dropped, kept[0])
        self.frames = kept
        live = {a.landmark for kf in kept for a in kf.assocs}
        for lm in [lm for lm in self.estimates if lm not in live]:
            del self.estimates[lm]
        return dropped

    def _marginal(self, dropped: list[Keyframe], first: Keyframe) -> tuple[np.ndarray, np.ndarray]:
        """What the dropped keyframes knew about the new first pose, as a Gaussian prior."""
        assert self.prior is not None
        # the new first pose's own measurements stay in the horizon: do not count them twice
        g2, v = self._graph([*dropped, first], self.prior, own=False)
        try:
            cov = gtsam.Marginals(g2, v).marginalCovariance(X(first.index))
        except RuntimeError:
            cov = np.diag([0.05, 0.05, 0.02]) ** 2
        return first.estimate.copy(), cov
