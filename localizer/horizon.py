"""The moving horizon: keyframe poses linked by odometry, their map measurements, the map points
they saw and the offsets of the wall faces they saw, truncated to the last N map objects (the
paper: N = 3).

What leaves the horizon is not forgotten: before keyframes are dropped, the factors that touch
them are linearised and the dropped variables eliminated (a fixed-lag smoother's
marginalisation), leaving one Gaussian on what stays: the oldest kept pose *and* the offsets of
the faces still in view, with their correlation. So a face's offset, once estimated from a pose
that other references fixed, keeps that knowledge while the robot drives on with nothing else to
go by, and the pose cannot slide along with the wall.

Map faces as variables (``wall_offsets = "all"``, the default): every wall face gets an offset
(metres along its normal) from its first sight, with a robust prior whose core is the model's
as-built tolerance and whose linear tail lets a wall stand 0.1-0.5 m elsewhere at a bounded
cost. Where references disagree, the estimate settles where most of them fit (the robust
priors add up like a median), and the face that stands elsewhere takes the difference as its
offset. The prior of a face still in view is never linearised (it stays robust for the rest of
its sight); only a face out of sight for ``face_memory`` metres is eliminated (one that
flickers in and out of view keeps its one variable and its one prior: brought in again at each
sight, the model's prior would pull the pose to the model once more each time), and its
estimate is remembered as the centre of its prior should it come into view again.
``"misfit"`` gives a face its offset only after it misfitted ``offset_after`` times; ``"off"``
trusts the model.

One element, one vote: the parallel faces of one wall element share its offset (a wall moves
as a whole, both sides and both parts of a door-split face), and a corner stands where its two
faces stand (its prior moves with their offsets), so a displaced wall's corners do not pin the
pose to the model beside it as two more references.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np

from bimloc.core import se2
from bimloc.localizer.associate import Association
from bimloc.localizer.config import HorizonConfig, NoiseConfig
from bimloc.localizer.factors import (
    WallRows,
    corner_prior,
    point_factor,
    point_residual,
    unit_normals,
    wall_factor,
)
from bimloc.localizer.redundancy import (
    block_covariance,
    layout,
    schur,
    updated_blocks,
    without_one,
)

# gtsam.Symbol's key: the character in the top byte, the index below (gtsam.symbol(c, i), without
# a call into the bindings; the graph is rebuilt at every detection)
_X, _L, _O = (ord(c) << 56 for c in "xlo")


def X(i: int) -> int:
    """The gtsam key of keyframe ``i``'s pose (symbol ``x``)."""
    return _X | int(i)


def L(i: int) -> int:
    """The gtsam key of map point ``i``'s position (symbol ``l``)."""
    return _L | int(i)


def offset_key(i: int) -> int:
    """The gtsam key of wall face ``i``'s offset variable (symbol ``o``)."""
    return _O | int(i)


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
    # the pose as reported online (right after its own optimisation) and its marginal covariance
    # (3 x 3, storey frame: x, y in m, yaw in rad); None where the solver could not give one
    online: np.ndarray | None = None
    cov: np.ndarray | None = None
    # its wall rows in association order, their constants computed once (``Horizon._rows``)
    wall_rows: WallRows | None = field(default=None, repr=False)
    wall_faces: list[str] | None = field(default=None, repr=False)  # the rows' faces, in order
    point_factors: list[gtsam.NonlinearFactor] | None = field(default=None, repr=False)


def odometry_sigmas(delta: np.ndarray, cfg: NoiseConfig, heading: float = 1.0) -> np.ndarray:
    """Sigmas of an odometry step in the frame of the earlier pose: along the robot's heading
    (the wheels' scale), across it (a differential drive cannot move sideways: only a heading
    error within the step shows there) and in yaw (the configured yaw sigma times ``heading``,
    the factor bimloc.localizer.headingnoise learns)."""
    dist = float(np.hypot(delta[0], delta[1]))
    along = max(cfg.odom_floor, cfg.odom_translation * dist)
    across = max(cfg.odom_floor, cfg.odom_lateral * dist)
    turn = cfg.odom_rotation * dist + cfg.odom_rotation_per_rad * abs(float(delta[2]))
    sr = max(cfg.odom_floor, heading * turn)
    return np.array([along, across, sr])


def odometry_noise(delta: np.ndarray, cfg: NoiseConfig, heading: float = 1.0) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Diagonal.Sigmas(odometry_sigmas(delta, cfg, heading))


def world_covariance(pose: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """A Pose2 tangent covariance (body-frame x, y, yaw, as GTSAM gives it) in the storey frame
    (``cov``: (3, 3) or a stack (k, 3, 3))."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    T = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return T @ cov @ T.T


class Horizon:
    def __init__(self, noise: NoiseConfig, cfg: HorizonConfig) -> None:
        self.noise, self.cfg = noise, cfg
        self.frames: list[Keyframe] = []
        # what the dropped keyframes knew, on the oldest kept pose and the offsets in `_carried`
        self.marginal: list[gtsam.NonlinearFactor] = []
        self._carried: set[str] = set()
        # map point -> its variable number, for every point ever seen: the numbers order the
        # keys, and so GTSAM's elimination, so a point seen again keeps its first number (the
        # rest of what is kept per point or face goes once nothing can read it, see _forget)
        self.landmarks: dict[str, int] = {}
        self.points: dict[str, np.ndarray] = {}  # landmark -> map position (its prior mean)
        self.estimates: dict[str, np.ndarray] = {}
        self.walls: dict[str, int] = {}  # wall face in the horizon -> offset variable number
        self.offset_estimates: dict[str, float] = {}  # wall face in the horizon -> estimate (m)
        self.learnt: dict[str, float] = {}  # face that left the horizon -> its last estimate (m)
        # the parallel faces of one element share its offset variable (a wall moves as a whole:
        # one element, one vote); face -> +-1 (its normal against the variable's), its normal
        self.sign: dict[str, float] = {}
        self.normals: dict[str, tuple[np.ndarray, str]] = {}  # face -> (unit normal, element)
        self.misfits: dict[str, int] = {}  # wall face -> keyframes where it did not fit
        self.qualified: set[str] = set()  # faces that get an offset when seen ("misfit" mode)
        self.elements_of: dict[str, tuple[str, ...]] = {}  # face / map point -> its elements
        self.point_faces: dict[str, tuple[tuple[str, np.ndarray, str], ...]] = {}  # corner -> faces
        # element -> the carried marginal's information (over `_carried_keys`) had that
        # element's priors never been in the graph (see bimloc.localizer.redundancy)
        self.alternatives: dict[str, np.ndarray] = {}
        self._carried_keys: list[int] = []
        # the carried marginal's information on `_carried_keys`, while it is that marginal
        self._carried_info: tuple[list[gtsam.NonlinearFactor], np.ndarray] | None = None
        self._params = gtsam.LevenbergMarquardtParams()
        self._params.setMaxIterations(cfg.iterations)
        self._params.setRelativeErrorTol(1e-4)
        self._params.setAbsoluteErrorTol(1e-6)
        self._travel = 0.0  # m of odometry since the horizon began
        self._seen_at: dict[str, float] = {}  # wall face -> travel when last seen
        self._next = 0
        self._next_offset = 0
        # factors kept between optimisations: keyframe -> (scale, heading factor), its odometry
        # step from the previous keyframe; face / map point -> (what it depends on, its prior)
        self._odometry: dict[int, tuple[tuple[float, float], gtsam.NonlinearFactor]] = {}
        self._priors: dict[tuple[str, str], tuple[tuple, gtsam.NonlinearFactor]] = {}
        self.odom_scale = 1.0  # calibrated odometry scale (see pipeline.Localizer._calibrate)
        self.heading_factor = 1.0  # on the odometry's heading sigmas (bimloc.localizer.headingnoise)
        self._wall_extra = np.array([noise.wall_map_distance, noise.wall_map_angle]) ** 2
        # a face never seen before that misfits (beyond noise.offset_flag, at the keyframe's
        # guess): either the pose or the face is off, so the next optimisation starts from both
        # (_other_start); face -> its misfit (m), opened since the last solve
        self._fresh: dict[str, float] = {}
        self._point_extra = np.array([noise.point_bearing, noise.point_range]) ** 2
        kernel = {"huber": gtsam.noiseModel.mEstimator.Huber, "cauchy": gtsam.noiseModel.mEstimator.Cauchy}
        self._offset_prior = gtsam.noiseModel.Robust.Create(
            kernel[noise.wall_offset_kernel].Create(noise.wall_offset_k),
            gtsam.noiseModel.Isotropic.Sigma(1, noise.wall_offset),
        )
        # a corner or column may stand elsewhere with its wall ("gaussian": the model is right)
        point = gtsam.noiseModel.Isotropic.Sigma(2, noise.map_point)
        self._point_prior = (
            gtsam.noiseModel.Robust.Create(kernel[noise.map_point_kernel].Create(noise.wall_offset_k), point)
            if noise.map_point_kernel in kernel
            else point
        )

    # -- building -------------------------------------------------------------------------
    def add(
        self, scan: int, stamp: float, odom: np.ndarray, guess: np.ndarray, assocs: list[Association]
    ) -> Keyframe:
        kf = Keyframe(self._next, scan, stamp, odom.copy(), guess.copy(), assocs)
        self._next += 1
        if not self.frames:
            c = self.cfg
            cov = np.diag([c.initial_sigma_xy, c.initial_sigma_xy, c.initial_sigma_yaw]) ** 2
            self.marginal = [
                gtsam.PriorFactorPose2(
                    X(kf.index), gtsam.Pose2(*guess), gtsam.noiseModel.Gaussian.Covariance(cov)
                )
            ]
            self._carried = set()
            self._carried_keys, self.alternatives = [X(kf.index)], {}
        if self.frames:
            self._travel += float(np.hypot(*se2.between(self.frames[-1].odom, odom)[:2]))
        self.frames.append(kf)
        for a in assocs:
            if a.kind == "wall":
                self._seen_at[a.landmark] = self._travel
            self.elements_of[a.landmark] = a.feature.elements or (a.feature.element,)
            for face, n, element in a.faces:  # a corner's faces: the corner stands where they do
                self.elements_of.setdefault(face, (element,))
                self.normals.setdefault(face, (n, element))
                self._seen_at[face] = self._travel
                if self.cfg.wall_offsets == "all" or face in self.qualified:
                    self._open(face, lambda a=a, n=self.normals[face][0]: self._misfit(guess, a, n))
            if a.kind == "wall":
                d = a.target[1] - a.target[0]
                self.normals.setdefault(
                    a.landmark, (np.array([-d[1], d[0]]) / np.hypot(*d), a.feature.element)
                )
            if a.kind != "wall" and a.landmark not in self.points:
                self.landmarks.setdefault(a.landmark, len(self.landmarks))
                self.points[a.landmark] = np.asarray(a.target, dtype=float)
                self.point_faces[a.landmark] = a.faces
            elif a.kind == "wall" and (self.cfg.wall_offsets == "all" or a.landmark in self.qualified):
                self._open(a.landmark, lambda a=a: self._misfit(guess, a))
        return kf

    @staticmethod
    def _misfit(pose: np.ndarray, a: Association, normal: np.ndarray | None = None) -> float:
        """How far (m, along the face normal) what the scan shows from ``pose`` stands from the
        model: a wall's segment from its face, or a corner from where the model draws it, along
        the ``normal`` of one of its faces (a face first seen through its corner)."""
        mid = se2.from_frame(pose, np.asarray(a.detected, dtype=float)).mean(axis=0)
        if normal is None:
            return float(unit_normals(a.target[:1], a.target[1:2])[0] @ (mid - a.target[0]))
        return float(normal @ (mid - np.asarray(a.target, dtype=float)))

    def _open(self, face: str, misfit: Callable[[], float] | None = None) -> None:
        """A face comes into the horizon: a fresh offset variable, centred where it was last
        (never seen: at the model, with its ``misfit`` (m, worked out only then) kept for the
        other starts, see _other_start)."""
        if face in self.walls:
            return
        n, element = self.normals[face]
        for other, var in self.walls.items():
            m, e = self.normals[other]
            if e == element and abs(float(n @ m)) > 0.999:  # the same wall: one offset
                self.walls[face] = var
                self.sign[face] = self.sign[other] * float(np.sign(n @ m))
                self.offset_estimates[face] = (
                    self.sign[face] * self.sign[other] * self.offset_estimates[other]
                )
                return
        self.walls[face] = self._next_offset
        self.sign[face] = 1.0
        self._next_offset += 1
        self.offset_estimates[face] = self.learnt.get(face, 0.0)
        if misfit is not None and face not in self.learnt:
            m = misfit()
            if abs(m) > self.noise.offset_flag:
                self._fresh[face] = m

    def suspect(self, kf: Keyframe) -> None:
        """``"misfit"`` mode: count each wall face's misfits (scored keyframe); a face that
        misfits ``offset_after`` times gets an offset variable from then on."""
        if self.cfg.wall_offsets != "misfit":
            return
        for a, r in zip(kf.assocs, kf.residual, strict=True):
            if a.kind != "wall" or a.landmark in self.qualified or r <= self.noise.inlier_chi:
                continue
            n = self.misfits.get(a.landmark, 0) + 1
            self.misfits[a.landmark] = n
            if n >= self.cfg.offset_after:
                self.qualified.add(a.landmark)
                self._open(a.landmark)

    def _faces_in(self, kf: Keyframe) -> set[str]:
        """The faces with offsets a keyframe measured, directly or through their corners."""
        out = {a.landmark for a in kf.assocs if a.landmark in self.walls}
        return out | {f for a in kf.assocs for f, _, _ in a.faces if f in self.walls}

    def _point_prior_factor(self, lm: str) -> gtsam.NonlinearFactor:
        """A map point's prior; a corner's moves with the offsets of its faces."""
        key = L(self.landmarks[lm])
        linked = [(f, self.sign[f] * n) for f, n, _ in self.point_faces.get(lm, ()) if f in self.walls]
        if len({self.walls[f] for f, _ in linked}) < len(linked):
            linked = linked[:1]
        if not linked or (len(linked) == 2 and abs(float(linked[0][1] @ linked[1][1])) > 0.95):
            return gtsam.PriorFactorPoint2(key, self.points[lm], self._point_prior)
        return corner_prior(
            key,
            [offset_key(self.walls[f]) for f, _ in linked],
            self.points[lm],
            np.array([n for _, n in linked]),
            self._point_prior,
        )

    def keep_walls(self, other: Horizon) -> None:
        """What another horizon learnt about the walls (after a re-localisation)."""
        self.learnt = {**other.learnt, **other.offset_estimates}
        self.misfits, self.qualified = other.misfits, other.qualified

    def offsets_in_view(self) -> dict[str, float]:
        """Face -> estimated offset (m, along its normal) for the association to expect."""
        return {**self.learnt, **self.offset_estimates}

    def _wall_rows(self, frames: list[Keyframe]) -> tuple[WallRows, list[Keyframe], list[int]]:
        """Every wall row of ``frames``: the rows, the keyframes they belong to (``rows.owner``
        indexes them) and the offset variables of their faces (``rows.wall`` indexes them)."""
        used = [kf for kf in frames if self._wall_faces(kf)]
        names = [lm for kf in used for lm in self._wall_faces(kf)]
        var = [self.walls.get(lm, -1) for lm in names]
        faces = sorted({x for x in var if x >= 0})
        col = {x: i for i, x in enumerate(faces)}
        rows = WallRows.stacked(
            [self._rows(kf) for kf in used],
            np.repeat(np.arange(len(used)), [len(self._wall_faces(kf)) for kf in used]),
            [col.get(x, -1) for x in var],
            [self.sign.get(lm, 1.0) for lm in names],
        )
        return rows, used, faces

    def _rows(self, kf: Keyframe) -> WallRows:
        """A keyframe's wall rows, computed once (its associations stay)."""
        if kf.wall_rows is None:
            walls = [a for a in kf.assocs if a.kind == "wall"]
            kf.wall_rows = WallRows(walls, self._wall_extra, self.noise.huber_k)
        return kf.wall_rows

    @staticmethod
    def _wall_faces(kf: Keyframe) -> list[str]:
        """The faces of a keyframe's wall rows, in association order (listed once)."""
        if kf.wall_faces is None:
            kf.wall_faces = [a.landmark for a in kf.assocs if a.kind == "wall"]
        return kf.wall_faces

    def _measurement_factors(self, frames: list[Keyframe]) -> list[gtsam.NonlinearFactor]:
        """One wall factor for the whole horizon, one range-bearing factor per point."""
        out: list[gtsam.NonlinearFactor] = []
        if any(self._wall_faces(kf) for kf in frames):
            rows, owners, faces = self._wall_rows(frames)
            okeys = [offset_key(var) for var in faces]
            out.append(wall_factor([X(kf.index) for kf in owners], rows, okeys))
        for kf in frames:
            out.extend(self._point_factors(kf))
        return out

    def _point_factors(self, kf: Keyframe) -> list[gtsam.NonlinearFactor]:
        """A keyframe's range-bearing factors, built once (its associations stay)."""
        if kf.point_factors is None:
            extra, k = self._point_extra, self.noise.huber_k
            kf.point_factors = [
                point_factor(X(kf.index), L(self.landmarks[a.landmark]), a, extra, k)
                for a in kf.assocs
                if a.kind != "wall"
            ]
        return kf.point_factors

    def _odometry_factor(self, prev: Keyframe, kf: Keyframe) -> gtsam.NonlinearFactor:
        """The odometry step between two keyframes, rebuilt only when the calibrated scale or
        the heading noise it depends on changed."""
        setting = (self.odom_scale, self.heading_factor)
        hit = self._odometry.get(kf.index)
        if hit is not None and hit[0] == setting:
            return hit[1]
        delta = se2.between(prev.odom, kf.odom) * np.array([self.odom_scale, self.odom_scale, 1.0])
        noise = odometry_noise(delta, self.noise, self.heading_factor)
        f = gtsam.BetweenFactorPose2(X(prev.index), X(kf.index), gtsam.Pose2(*delta), noise)
        self._odometry[kf.index] = (setting, f)
        return f

    def _cached_prior(self, name: tuple[str, str], make, *depends) -> gtsam.NonlinearFactor:
        """A map prior, rebuilt only when what it depends on changed."""
        hit = self._priors.get(name)
        if hit is not None and hit[0] == depends:
            return hit[1]
        f = make()
        self._priors[name] = (depends, f)
        return f

    def _graph(
        self, frames: list[Keyframe], measured: list[Keyframe], priors: set[str] | None = None
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, set[str], dict[str, gtsam.NonlinearFactor]]:
        """The carried marginal, odometry along ``frames``, the measurements of ``measured``,
        map point priors, and the robust prior of each face in ``priors`` (default: every face
        in the graph). Returns the graph, its starting values, the faces it holds and its map
        priors (face / map point -> its prior factor)."""
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for f in self.marginal:
            g.add(f)
        seen: set[str] = set()
        faces = set(self._carried)
        for i, kf in enumerate(frames):
            # by keyword: the bindings try every overload before Pose2's on a positional value
            v.insert(X(kf.index), pose2=gtsam.Pose2(*kf.estimate.tolist()))
            if i:
                g.add(self._odometry_factor(frames[i - 1], kf))
        for kf in measured:
            seen.update(a.landmark for a in kf.assocs if a.kind != "wall")
            faces.update(self._faces_in(kf))
        for f in self._measurement_factors(measured):
            g.add(f)
        held: dict[str, gtsam.NonlinearFactor] = {}
        for lm in seen:
            linked = tuple((self.walls.get(f), self.sign.get(f)) for f, _, _ in self.point_faces.get(lm, ()))
            held[lm] = self._cached_prior(("l", lm), lambda lm=lm: self._point_prior_factor(lm), linked)
            v.insert(L(self.landmarks[lm]), self.estimates.get(lm, self.points[lm]))
        done: set[int] = set()
        for lm in sorted(faces):  # one prior and one value per variable (a wall's faces share it)
            var = self.walls[lm]
            if var in done:
                continue
            done.add(var)
            key, s = offset_key(var), self.sign[lm]
            if priors is None or lm in priors:
                mean = s * self.learnt.get(lm, 0.0)
                held[lm] = self._cached_prior(
                    ("o", lm),
                    lambda key=key, mean=mean: gtsam.PriorFactorVector(
                        key, np.array([mean]), self._offset_prior
                    ),
                    key,
                    mean,
                )
            v.insert(key, np.array([s * self.offset_estimates.get(lm, 0.0)]))
        for f in held.values():
            g.add(f)
        return g, v, faces, held

    # -- solving --------------------------------------------------------------------------
    def optimise(self) -> np.ndarray:
        """MAP estimate of the whole horizon (warm-started); returns the newest pose and sets
        its marginal covariance (``Keyframe.cov``, storey frame)."""
        g, v, faces, priors = self._graph(self.frames, self.frames)
        result = gtsam.LevenbergMarquardtOptimizer(g, v, self._params).optimize()
        result = self._other_start(g, v, result)
        # the values read back in bulk, each kind in key order: poses (the frames' order),
        # map points (symbol l, by number) and offsets (symbol o, by variable)
        for kf, pose in zip(self.frames, gtsam.utilities.extractPose2(result), strict=True):
            kf.estimate = pose.copy()
        points = sorted((self.landmarks[lm], lm) for lm in priors if lm in self.landmarks)
        if points:
            for (_, lm), p in zip(points, gtsam.utilities.extractVectors(result, "l"), strict=True):
                self.estimates[lm] = p.copy()
        variables = sorted({self.walls[f] for f in faces})
        if variables:
            value = dict(
                zip(variables, gtsam.utilities.extractVectors(result, "o")[:, 0].tolist(), strict=True)
            )
            for lm, j in self.walls.items():
                if j in value:
                    self.offset_estimates[lm] = self.sign[lm] * value[j]
        last = self.frames[-1]
        last.online = last.estimate.copy()
        if self.cfg.covariance:
            last.cov = self._covariance(g, result, priors)
        return last.estimate

    def _other_start(
        self, g: gtsam.NonlinearFactorGraph, v: gtsam.Values, result: gtsam.Values
    ) -> gtsam.Values:
        """The best of the local minima of the same cost ``g`` that a fresh face's misfit opens.

        A face never seen before that does not fit where the model draws it (its misfit at the
        keyframe's guess beyond ``offset_flag``) is either standing elsewhere with the pose
        right, or where the model draws it with the pose off. The robust offset priors make LM
        keep whichever its start implies, so ``result`` (started from ``v``: the offset at the
        model, the pose at the guess) is compared with a solve started from each of:

        - the wall moved: every fresh face at its misfit, the poses where they are;
        - the pose moved, one start per fresh face: ``result`` translated as a whole (poses,
          map points, every face's offset with its measurements) by what brings that face to
          the model. A rigid translation leaves odometry and measurements as they fit, so the
          start differs only in the map priors and the carried marginal: the consensus that
          face would join, where the references in the horizon outvote the ones the pose
          followed so far.

        The one with the lowest total cost (robust losses included) wins.
        """
        fresh, self._fresh = self._fresh, {}
        fresh = {f: m for f, m in fresh.items() if f in self.walls and v.exists(offset_key(self.walls[f]))}
        if not fresh:
            return result
        alt = gtsam.Values(v)
        for face, misfit in fresh.items():
            alt.update(offset_key(self.walls[face]), np.array([self.sign[face] * misfit]))
        starts = [alt]
        starts += [
            self._translated(result, -misfit * self.normals[face][0]) for face, misfit in fresh.items()
        ]
        best, cost = result, g.error(result)
        for start in starts:
            other = gtsam.LevenbergMarquardtOptimizer(g, start, self._params).optimize()
            c = g.error(other)
            if c < cost:
                best, cost = other, c
        return best

    def _translated(self, values: gtsam.Values, shift: np.ndarray) -> gtsam.Values:
        """``values`` with every pose and map point moved by ``shift`` (world, m) and every
        face's offset by as much as its measurements then move it (``shift`` along its normal)."""
        out = gtsam.Values(values)
        for kf in self.frames:
            p = out.atPose2(X(kf.index))
            out.update(X(kf.index), gtsam.Pose2(p.x() + shift[0], p.y() + shift[1], p.theta()))
        for j in (self.landmarks[lm] for lm in self.points):
            if out.exists(L(j)):
                # erased and inserted as the graph's values are: a numpy point is stored as a
                # dynamic Vector by gtsam 4.2, whose update would try to write a Point2 over it
                moved = np.asarray(out.atVector(L(j))) + shift
                out.erase(L(j))
                out.insert(L(j), moved)
        done: set[int] = set()
        for face, var in self.walls.items():
            key = offset_key(var)
            if var in done or not out.exists(key):
                continue
            done.add(var)
            n = self.sign[face] * self.normals[face][0]
            out.update(key, out.atVector(key) + float(n @ shift))
        return out

    def _dense(self, g: gtsam.NonlinearFactorGraph | gtsam.GaussianFactorGraph, values: gtsam.Values):
        """The graph's information at ``values`` (``g`` nonlinear, or already linearised
        there) as a dense matrix, its layout and size."""
        keys = list(values.keys())
        index, n = layout(keys)
        order = gtsam.Ordering()
        for k in keys:
            order.push_back(k)
        lin = g if isinstance(g, gtsam.GaussianFactorGraph) else g.linearize(values)
        H, _ = lin.hessian(order)
        return H, index, n, lin

    @staticmethod
    def _informations(
        lin: gtsam.GaussianFactorGraph, which: range, index: dict[int, slice]
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each factor ``which`` of a graph's linearisation ``lin``: the columns it touches and its
        information on them (``_graph`` puts the carried marginal first, the map priors last)."""
        out = []
        for i in which:
            lf = lin.at(i)
            keys = lf.keys()  # a gtsam KeyVector
            at = [index[k] for k in keys]
            cols = (
                np.concatenate([np.arange(c.start, c.stop) for c in at])
                if len(at) > 1
                else np.arange(at[0].start, at[0].stop)
            )
            out.append((cols, lf.information()))
        return out

    def _carried_columns(self, index) -> np.ndarray:
        """The columns of ``_carried_keys`` in a dense layout ``index`` (key -> slice), in order."""
        return np.concatenate([np.arange(index[k].start, index[k].stop) for k in self._carried_keys])

    def _carried_information(self, lin: gtsam.GaussianFactorGraph, index, n: int) -> np.ndarray:
        """The dense information of the carried marginal (the first factors of ``_graph``'s graph)
        on ``_carried_keys``, in their order. A marginal that came from a marginalisation is
        linear (relinearised elsewhere, only its linear term moves), so its information is
        worked out once for as long as it is carried."""
        hit = self._carried_info
        if hit is not None and hit[0] is self.marginal:
            return hit[1]
        out = np.zeros((n, n))
        for c, M in self._informations(lin, range(len(self.marginal)), index):
            out[np.ix_(c, c)] += M
        idx = self._carried_columns(index)
        out = out[np.ix_(idx, idx)]
        if all(isinstance(f, gtsam.LinearContainerFactor) for f in self.marginal):
            self._carried_info = (self.marginal, out)
        return out

    def _priors_in(self, lin: gtsam.GaussianFactorGraph, priors: dict, index) -> list:
        """The information of each map prior of ``_graph``'s graph, linearised as ``lin``."""
        return self._informations(lin, range(lin.size() - len(priors), lin.size()), index)

    def _by_element(
        self, priors: dict[str, gtsam.NonlinearFactor], lin, index
    ) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(element, columns, information) of each map prior of ``_graph``'s graph, linearised as
        ``lin``, once for each element it belongs to (a corner counts for each wall it joins)."""
        return [
            (e, c, M)
            for lm, (c, M) in zip(priors, self._priors_in(lin, priors, index), strict=True)
            for e in self.elements_of.get(lm, (lm,))
        ]

    @staticmethod
    def _scatter(
        pairs: list[tuple[str, np.ndarray, np.ndarray]], row: dict[str, int], n: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``_by_element``'s blocks laid out for a stack (one (n, n) matrix per element, in the
        order ``row`` gives): the flat places of their entries, the entries, and the flat places
        of the columns they touch in a (k, n) table. Added with ``np.add.at`` (or subtracted),
        they accumulate one after another, as one assignment per block would."""
        if not pairs:
            return np.zeros(0, int), np.zeros(0), np.zeros(0, int)
        at = [((row[e] * n + c[:, None]) * n + c).ravel() for e, c, _ in pairs]
        cols = [row[e] * n + c for e, c, _ in pairs]
        return np.concatenate(at), np.concatenate([M.ravel() for _, _, M in pairs]), np.concatenate(cols)

    def _covariance(
        self, g: gtsam.NonlinearFactorGraph, values: gtsam.Values, priors: dict[str, gtsam.NonlinearFactor]
    ) -> np.ndarray | None:
        """The newest pose's marginal covariance (storey frame) and, with ``redundancy``, as
        uncertain as it would be if any one element, in view or carried, stood elsewhere."""
        last = self.frames[-1]
        H, index, n, lin = self._dense(g, values)
        cols = index[X(last.index)]
        cov = block_covariance(H, cols)
        if cov is None:  # indeterminate: nothing fixes some direction at all
            return None
        out = world_covariance(last.estimate, cov)
        if not self.cfg.redundancy:
            return out
        cap = self.cfg.redundancy_cap
        # a wall farther off than the gate would not have matched: the position is known to the
        # gate even with no element left. Odometry ties the horizon's poses into one, so the
        # bound goes on the newest pose alone (on every pose it adds up, and a dozen of them
        # say a sixth of the gate); the heading's bound stays on each pose
        floor = np.zeros(n)
        starts = np.array([index[X(kf.index)].start for kf in self.frames])
        floor[starts + 2] = 1 / np.pi**2
        floor[cols.start : cols.start + 2] = 1 / cap**2
        # each element's change to the information: its priors out and, if it has an
        # alternative, the carried marginal swapped for that
        pairs = self._by_element(priors, lin, index)
        in_view = {e for e, _, _ in pairs}
        names = sorted(in_view | set(self.alternatives))
        row = {e: i for i, e in enumerate(names)}
        D, touched = np.zeros((len(names), n, n)), np.zeros((len(names), n), bool)
        at, M, hit = self._scatter(pairs, row, n)
        np.subtract.at(D.reshape(-1), at, M)
        touched.reshape(-1)[hit] = True
        if self.alternatives:
            idx = self._carried_columns(index)
            carried = self._carried_information(lin, index, n)
            alt = np.array([row[e] for e in self.alternatives])
            D[alt[:, None, None], idx[None, :, None], idx[None, None, :]] += (
                np.array(list(self.alternatives.values())) - carried
            )
            touched[alt[:, None], idx] = True
        try:
            S = np.linalg.inv(H + np.diag(floor))
        except np.linalg.LinAlgError:
            return out
        blocks, ok = updated_blocks(S, cols, touched, D)
        others = world_covariance(last.estimate, blocks)[:, :2, :2]
        others[~ok] = np.eye(2) * cap**2
        out[:2, :2], grows = without_one(out[:2, :2], others, cap)
        # an alternative no longer differing from what the horizon knows is forgotten
        for e, grow in zip(names, grows, strict=True):
            if e in self.alternatives and e not in in_view and grow < self.cfg.redundancy_forget**2:
                del self.alternatives[e]
        return out

    def offset(self, face: str) -> float | None:
        """The wall face's estimated offset (m, along its normal), if it has had a variable."""
        if face in self.offset_estimates:
            return self.offset_estimates[face]
        return self.learnt.get(face)

    def score(self, kf: Keyframe) -> None:
        """Whitened residual of each association at the current estimate, and whether the
        robust optimiser kept it (residual within ``inlier_chi``)."""
        extra_p = self._point_extra
        kf.residual = [0.0] * len(kf.assocs)
        walls = [i for i, a in enumerate(kf.assocs) if a.kind == "wall"]
        if walls:
            offsets = np.array([self.offset(kf.assocs[i].landmark) or 0.0 for i in walls])
            rows = self._rows(kf).mapped(wall=range(len(walls)))
            ew0, ew1, _, _, _ = rows.residuals(kf.estimate, offsets)
            for i, r in zip(walls, np.hypot(ew0, ew1).tolist(), strict=True):
                kf.residual[i] = r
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
        self._marginalise(dropped, kept)
        self.frames = kept
        for kf in dropped:
            self._odometry.pop(kf.index, None)
        live = {a.landmark for kf in kept for a in kf.assocs}
        for lm in [lm for lm in self.estimates if lm not in live]:
            del self.estimates[lm]
        self._forget(dropped)
        return dropped

    def _forget(self, dropped: list[Keyframe]) -> None:
        """Drop what is kept per map point or face once nothing can read it: the point or face
        is in no keyframe of the horizon nor of ``dropped`` (still to be scored, see
        pipeline.Localizer._done) and has no offset variable (out of the face memory). Seen
        again, it is built again from its association, as at its first sight: from the map's
        geometry, so the same values while the map stays as it was (a map changed since gives
        the new geometry, where the table would have kept the old). Its variable number
        (``landmarks``) and what was learnt of it (``learnt``, ``misfits``) stay. So a long run
        keeps what the horizon holds, not everything it has seen."""
        names = set(self.walls)
        for kf in (*dropped, *self.frames):
            for a in kf.assocs:
                names.add(a.landmark)
                names.update(f for f, _, _ in a.faces)
        for table in (self.points, self.point_faces, self.normals, self.elements_of, self._seen_at):
            for name in [n for n in table if n not in names]:
                del table[name]
        for key in [k for k in self._priors if k[1] not in names]:
            del self._priors[key]

    def _marginalise(self, dropped: list[Keyframe], kept: list[Keyframe]) -> None:
        """Replace the dropped keyframes by what they knew about the new first pose and the
        offsets of the faces still in view (one joint Gaussian). Faces no kept keyframe sees
        are eliminated with their prior; the priors of faces still in view stay outside, robust."""
        first = kept[0]
        # a face seen lately keeps its one variable and its one prior while out of sight: a
        # face that flickers in and out of view must not bring its model prior in again and
        # again (each would pull the pose to the model once more)
        recent = self._travel - self.cfg.face_memory
        live = {f for kf in kept for f in self._faces_in(kf)} | {
            f for f in self.walls if self._seen_at.get(f, -np.inf) >= recent
        }
        live |= {f for f in self.walls if self.walls[f] in {self.walls[g] for g in live}}
        held = self._carried | {f for kf in dropped for f in self._faces_in(kf)}
        # the new first pose's own measurements stay in the horizon: do not count them twice
        g2, v, faces, priors = self._graph([*dropped, first], dropped, priors=held - live)
        keep = [X(first.index)] + [offset_key(v) for v in sorted({self.walls[f] for f in faces & live})]
        try:
            lin = g2.linearize(v)
            marginal = lin.marginal(keep)
            if self.cfg.covariance and self.cfg.redundancy:
                self.alternatives = self._carry_alternatives(lin, v, priors, keep)
            self.marginal = [gtsam.LinearContainerFactor(marginal.at(i), v) for i in range(marginal.size())]
            self._carried = faces & live
            self._carried_keys = keep
        except RuntimeError:
            cov = np.diag([0.05, 0.05, 0.02]) ** 2
            noise = gtsam.noiseModel.Gaussian.Covariance(cov)
            self.marginal = [gtsam.PriorFactorPose2(X(first.index), gtsam.Pose2(*first.estimate), noise)]
            self._carried = set()
            self._carried_keys, self.alternatives = [X(first.index)], {}
        for face in [f for f in self.walls if f not in live]:
            self.learnt[face] = self.offset_estimates.pop(face)
            del self.walls[face], self.sign[face]

    def _carry_alternatives(
        self,
        lin: gtsam.GaussianFactorGraph,
        v: gtsam.Values,
        priors: dict[str, gtsam.NonlinearFactor],
        keep: list[int],
    ) -> dict[str, np.ndarray]:
        """What the marginal onto ``keep`` would be without each element's priors, for every
        element with priors among the dropped part or an alternative already (``lin``: the
        marginalisation's graph, linearised at ``v``)."""
        H, index, n, _ = self._dense(lin, v)
        pairs = self._by_element(priors, lin, index)
        by_element = {e for e, _, _ in pairs}
        cols = np.concatenate([np.arange(n)[index[k]] for k in keep])
        names = sorted(by_element | set(self.alternatives))
        row = {e: i for i, e in enumerate(names)}
        He = np.repeat(H[None], len(names), axis=0)
        if pairs:
            at, M, _ = self._scatter(pairs, row, n)
            P = np.zeros((len(names), n, n))
            np.add.at(P.reshape(-1), at, M)
            He -= P
        if self.alternatives:
            # an alternative replaces the carried marginal on the keys it was carried over
            carried = self._carried_information(lin, index, n)
            at = self._carried_columns(index)
            i = np.array([j for j, e in enumerate(names) if e in self.alternatives])
            He[i[:, None, None], at[None, :, None], at[None, None, :]] += (
                np.array([self.alternatives[names[j]] for j in i]) - carried
            )
        out = dict(zip(names, schur(He, cols), strict=True))
        if len(out) > self.cfg.redundancy_elements:  # the most recently seen ones stay
            recent = {
                e
                for kf in self.frames[-self.cfg.max_poses :]
                for a in kf.assocs
                for e in self.elements_of[a.landmark]
            }
            out = {e: A for e, A in out.items() if e in recent or e in by_element} or out
        return out
