"""The per-scan step, as the paper's Fig. 7 draws it:

    query perceivable features nearby -> split-and-merge extraction -> map->sensor association
    -> add pose and measurements to the factor graph -> truncate horizon to N objects
    -> optimise the MAP estimate

Detection runs when the robot has driven ``trigger_distance`` (or turned ``trigger_angle``)
since the last one; in between, odometry carries the last estimate, so every scan has a pose.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bimloc.core import se2
from bimloc.core.bag import Scan, Sensor
from bimloc.core.raycast import first_hits, first_hits_brute
from bimloc.localizer.associate import Association, associate
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.covariance import propagate
from bimloc.localizer.extract import ScanFeatures, extract, scan_points
from bimloc.localizer.geometry import GeometryCache, MapGeometry, prepare
from bimloc.localizer.headingnoise import HeadingNoise
from bimloc.localizer.horizon import Horizon, Keyframe, odometry_sigmas
from bimloc.localizer.lost import SEARCHED, Event, LostMonitor, relocalise
from bimloc.localizer.predict import Prediction, predict
from bimloc.query.features import MapFeature

MapSource = Callable[[float, float, float], list[MapFeature]]


@dataclass
class Detection:
    """What one detection saw, for plots and explanations."""

    scan: int
    stamp: float
    pose: np.ndarray  # the MAP estimate right after the optimisation
    assocs: list[Association]
    n_segments: int


@dataclass
class Localizer:
    map_source: MapSource
    sensor: Sensor
    initial_pose: np.ndarray
    min_face_length: float
    cfg: LocalizerConfig = field(default_factory=LocalizerConfig)
    on_keyframe_done: Callable[[Keyframe], None] | None = None  # a keyframe left the horizon
    # the unoptimised visibility (every ray against every face, map arrays rebuilt per query):
    # the oracle for tests and the speed benchmark's baseline, same results
    reference: bool = False
    # how many of the last detections ``detections`` keeps (None: all of them, for a replay's
    # result, plots, --out-bag and explanations); a live run reads only the last one, and keeping
    # every one would grow with the distance driven. The step itself reads only the last one.
    keep_detections: int | None = None

    def __post_init__(self) -> None:
        if self.keep_detections is not None and self.keep_detections < 1:
            raise ValueError(f"keep_detections must be None or >= 1, not {self.keep_detections}")
        self.horizon = Horizon(self.cfg.noise, self.cfg.horizon)
        self.lost = LostMonitor(self.cfg)
        self.detections: list[Detection] | deque[Detection] = (
            [] if self.keep_detections is None else deque(maxlen=self.keep_detections)
        )
        self._anchor: tuple[np.ndarray, np.ndarray] | None = None  # (odometry, estimate) last keyframe
        self._memo: tuple | None = None  # the last scan's step from the anchor (``_since_anchor``)
        h = self.cfg.horizon
        self._anchor_cov = np.diag([h.initial_sigma_xy, h.initial_sigma_xy, h.initial_sigma_yaw]) ** 2
        self._cache: tuple[np.ndarray, list[MapFeature], MapGeometry] | None = None
        self._map_version: object = None
        self._geometry_cache = GeometryCache()
        self._caster = first_hits_brute if self.reference else first_hits
        self.odom_scale = 1.0
        self._cal_start: Keyframe | None = None
        self._cal = (0.0, 0.0)  # forgetting sums of estimated and odometry displacement
        self.heading = HeadingNoise(self.cfg.heading_noise, self.cfg.noise)
        if self.cfg.max_range > 0:
            s = self.sensor
            self.sensor = Sensor(
                s.mount, s.angle_min, s.angle_max, s.range_min, min(s.range_max, self.cfg.max_range)
            )

    # -- the step ------------------------------------------------------------------------
    def step(self, scan: Scan) -> np.ndarray:
        """The pose of this scan in the storey frame."""
        pose = self.predict_pose(scan.odom)
        if not self._detection_due(scan.odom):
            return pose
        features = self.query_perceivable_features_nearby(pose)
        scan_features = self.split_and_merge(scan)
        visible = predict(self._geometry(features), pose, self.sensor, caster=self._caster)
        assocs = self.associate_map_to_sensor(scan_features, pose, visible, self.covariance(scan.odom))
        kf = self.add_pose_and_measurements(scan, pose, assocs)
        self.truncate_horizon_to_n_objects()
        pose = self.optimise_map_estimate()
        self._watch(scan, kf, features, scan_features)
        return self.predict_pose(scan.odom)

    def predict_pose(self, odom: np.ndarray) -> np.ndarray:
        if self._anchor is None:
            return self.initial_pose.copy()
        return se2.compose(self._anchor[1], self._since_anchor(odom)[1])

    def _since_anchor(self, odom: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The odometry step from the last keyframe to ``odom`` (odometry frame) and that step
        scaled by the calibrated odometry scale; one scan asks for it up to four times (its
        pose, whether a detection is due, its covariance), so the last answer is kept."""
        assert self._anchor is not None
        key = (odom.tolist(), self._anchor, self.odom_scale)
        memo = self._memo
        if memo is not None and memo[0][0] == key[0] and memo[0][1] is key[1] and memo[0][2] == key[2]:
            return memo[1]
        raw = se2.between(self._anchor[0], odom)
        scaled = raw.copy()
        scaled[:2] *= self.odom_scale
        self._memo = (key, (raw, scaled))
        return raw, scaled

    def covariance(self, odom: np.ndarray) -> np.ndarray:
        """Covariance (storey frame) of ``predict_pose(odom)``: the last keyframe's marginal,
        carried by the odometry noise since (nan where the solver could not give one)."""
        if self._anchor is None:
            return self._anchor_cov.copy()
        d = self._since_anchor(odom)[1]
        sigmas = odometry_sigmas(d, self.cfg.noise, self.heading.factor)
        return propagate(self._anchor[1], self._anchor_cov, d, sigmas)

    def _detection_due(self, odom: np.ndarray) -> bool:
        if self._anchor is None:
            return True
        d = self._since_anchor(odom)[0]
        return bool(np.hypot(d[0], d[1]) >= self.cfg.trigger_distance or abs(d[2]) >= self.cfg.trigger_angle)

    def query_perceivable_features_nearby(self, pose: np.ndarray) -> list[MapFeature]:
        """Ask the map (only perceivable features come back), and reuse the answer while the
        robot stays within ``requery_distance`` of where it asked: the question covers
        ``query_radius`` around the sensor (the mount's offset included) from anywhere in that
        margin, so reusing it changes no prediction, only how often the map is asked."""
        c = self.cfg
        # a map source that follows the graph's changes (bimloc.query.follow.LocalMap) counts
        # them in ``version``: a switch seen since the last answer means asking again
        version = getattr(self.map_source, "version", None)
        if (
            self._cache is not None
            and version == self._map_version
            and np.hypot(*(pose[:2] - self._cache[0])) < c.requery_distance
        ):
            return self._cache[1]
        self._map_version = version
        radius = c.query_radius + c.requery_distance + float(np.hypot(*self.sensor.origin))
        feats = self.map_source(float(pose[0]), float(pose[1]), radius)
        geo = prepare(feats) if self.reference else self._geometry_cache.prepare(feats, pose[:2], radius)
        self._cache = (pose[:2].copy(), feats, geo)
        return feats

    def _geometry(self, features: list[MapFeature]) -> MapGeometry:
        """The prepared arrays of the last map answer (built once per query)."""
        assert self._cache is not None and self._cache[1] is features
        return self._cache[2]

    def split_and_merge(self, scan: Scan) -> ScanFeatures:
        s = self.sensor
        pts = scan_points(scan.ranges, scan.angles, s.mount, s.range_min, s.range_max)
        return extract(pts, s.origin, self.cfg.extract)

    def associate_map_to_sensor(
        self, feats: ScanFeatures, pose: np.ndarray, visible: Prediction, cov: np.ndarray | None = None
    ) -> list[Association]:
        """``cov``: the pose's covariance (storey frame); its heading narrows the angle gate.
        With ``associate.face_turn`` the map's distance sigma is how far a face's ends may stand
        from the model (a short face's direction is known less well)."""
        offsets = self.horizon.offsets_in_view()
        var = np.inf if cov is None or not np.isfinite(cov[2, 2]) else float(cov[2, 2])
        var += self.cfg.noise.wall_map_angle**2
        a = self.cfg.associate
        tolerance = self.cfg.noise.wall_map_distance if a.face_turn else 0.0
        return associate(feats, pose, visible, self.min_face_length, a, offsets, var, tolerance)

    def add_pose_and_measurements(self, scan: Scan, pose: np.ndarray, assocs: list[Association]) -> Keyframe:
        return self.horizon.add(scan.index, scan.stamp, scan.odom, pose, assocs)

    def truncate_horizon_to_n_objects(self) -> None:
        for kf in self.horizon.truncate():
            self._done(kf)

    def optimise_map_estimate(self) -> np.ndarray:
        est = self.horizon.optimise()
        last = self.horizon.frames[-1]
        self._anchor = (last.odom.copy(), est.copy())
        self._anchor_cov = last.cov if last.cov is not None else np.full((3, 3), np.nan)
        return est

    # -- bookkeeping ----------------------------------------------------------------------
    def _done(self, kf: Keyframe) -> None:
        self.horizon.score(kf)
        self._calibrate(kf)
        self.horizon.heading_factor = self.heading.update(kf, self.odom_scale)
        if self.on_keyframe_done is not None:
            self.on_keyframe_done(kf)

    def _calibrate(self, kf: Keyframe) -> None:
        """Odometry scale from final estimates: displacement over each metre driven, estimated
        vs odometry, with a ~30 m memory. Where the map fixes the position along the path the
        ratio shows the wheels' scale error; where it does not, the estimate follows the scaled
        odometry and the ratio stays put. Used for the factors and between detections."""
        c = self.cfg.odometry_scale
        start = self._cal_start
        if start is None or not c.enabled:
            self._cal_start = kf
            return
        d_odom = float(np.hypot(*se2.between(start.odom, kf.odom)[:2]))
        if d_odom < c.chunk:
            return
        d_est = float(np.hypot(*(kf.estimate[:2] - start.estimate[:2])))
        f = float(np.exp(-d_odom / c.memory))
        self._cal = (self._cal[0] * f + d_est, self._cal[1] * f + d_odom)
        if self._cal[1] >= c.min_distance:
            # the wheels read (1 + s) times the distance with |s| <= max_error: the correction
            # 1 / (1 + s) lies within 1 / (1 + max_error) .. 1 / (1 - max_error)
            lo, hi = 1.0 / (1.0 + c.max_error), 1.0 / (1.0 - c.max_error)
            self.odom_scale = float(np.clip(self._cal[0] / self._cal[1], lo, hi))
            self.horizon.odom_scale = self.odom_scale
        self._cal_start = kf

    def finish(self) -> None:
        """Hand the keyframes still in the horizon to ``on_keyframe_done``."""
        for kf in self.horizon.frames:
            self._done(kf)
        self.horizon.frames = self.horizon.frames[-1:]

    def _watch(self, scan: Scan, kf: Keyframe, features: list[MapFeature], feats: ScanFeatures) -> None:
        prev = self.detections[-1].pose if self.detections else self.initial_pose
        moved = float(np.hypot(*(kf.estimate[:2] - prev[:2])))
        self.horizon.score(kf)
        self.horizon.suspect(kf)
        self.detections.append(
            Detection(scan.index, scan.stamp, kf.estimate.copy(), kf.assocs, len(feats.segments))
        )
        problem = self.lost.update(scan.stamp, scan.index, moved, len(kf.assocs), kf.residual)
        # exploding residuals alone do not mean the pose is elsewhere; no matches or a wrong
        # start do: search around for the pose that explains the scan by map features, and
        # again further on while that search has not found it
        if not self.cfg.lost.relocalize:
            return
        if problem not in SEARCHED and not (problem is None and self.lost.search_again()):
            return
        found = relocalise(
            self.map_source(
                *map(float, kf.estimate[:2]), self.cfg.query_radius + self.cfg.lost.search_radius
            ),
            feats,
            kf.estimate,
            self.sensor,
            self.min_face_length,
            self.cfg,
        )
        if found is not None:
            self.relocalised(scan, found)

    def relocalised(self, scan: Scan, pose: np.ndarray) -> None:
        """Restart the horizon at a pose found from the semantic features."""
        for kf in self.horizon.frames:
            self._done(kf)
        old, self.horizon = self.horizon, Horizon(self.cfg.noise, self.cfg.horizon)
        self.horizon.odom_scale = self.odom_scale
        self.horizon.heading_factor = self.heading.factor
        self.horizon.keep_walls(old)  # what was learnt about misfitting walls still holds
        self._cal_start = None
        self.heading.restart()
        self._anchor = (scan.odom.copy(), pose.copy())
        self.lost.lost = False
        self.lost.events.append(
            Event(
                scan.stamp,
                scan.index,
                "relocalised",
                f"re-localised at x={pose[0]:.2f} y={pose[1]:.2f} yaw={pose[2]:.3f}",
            )
        )
