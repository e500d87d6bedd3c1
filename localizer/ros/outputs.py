"""The localizer's results as ROS messages, one scan at a time: what ``--out-bag`` writes and
what ``bimloc live`` publishes are the same messages from the same code.

Per scan, stamped with the scan's time:

- ``pose``: geometry_msgs/PoseWithCovarianceStamped of ``base`` in ``map`` (the storey frame),
  the 3x3 (x, y, yaw) covariance placed in ROS's 6x6 row-major (x, y, z, roll, pitch, yaw);
  z, roll and pitch, which a planar robot does not estimate, are left 0 as AMCL leaves them;
- ``tf``: ``map -> odom`` (REP-105: the localizer owns map -> odom, odometry owns odom -> base),
  the estimate composed with the inverse of the odometry pose at the scan;
- ``associations`` (at each detection): visualization_msgs/MarkerArray of the map features the
  scan matched (green) and of what the scan showed of them (orange, placed by the estimate);
- ``path`` (every ``path_period`` s of data, and at the end): nav_msgs/Path of the pose at every
  detection so far, or at the last ``path_poses`` (a Path per scan of every scan would grow
  quadratically; a whole run's Path each second grows quadratically over a long live run);
- ``flagged`` (when it changes): walls whose estimated offset from the model exceeds
  ``offset_flag`` (red, labelled in cm), learnt from keyframes as they leave the horizon.

``map`` (once, latched): the storey's map: perceivable opaque faces grey, glass light blue,
switched-off or unperceivable features faint, columns blue, corners purple.
"""

from __future__ import annotations

import itertools
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bimloc.core import se2
from bimloc.core.rosbag import Messages, ns, yaw_quat
from bimloc.localizer.horizon import Keyframe
from bimloc.localizer.pipeline import Detection
from bimloc.query.features import MapFeature

TOPICS: dict[str, tuple[str, str]] = {
    "pose": ("/bimloc/pose", "geometry_msgs/msg/PoseWithCovarianceStamped"),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
    "path": ("/bimloc/path", "nav_msgs/msg/Path"),
    "map": ("/bimloc/map", "visualization_msgs/msg/MarkerArray"),
    "associations": ("/bimloc/associations", "visualization_msgs/msg/MarkerArray"),
    "flagged": ("/bimloc/flagged_walls", "visualization_msgs/msg/MarkerArray"),
}
LATCHED = ("map",)
_MARKER = "visualization_msgs/msg/Marker"
LINE_LIST, SPHERE_LIST, TEXT, DELETEALL = 5, 7, 9, 3
_IDX = (0, 1, 5)  # x, y, yaw in ROS's 6x6 pose covariance


@dataclass(frozen=True)
class Frames:
    """The TF frame names the poses are published in (REP-105: map -> odom -> base_link)."""

    map: str = "map"
    odom: str = "odom"
    base: str = "base_link"


def covariance6(cov: np.ndarray | None) -> np.ndarray:
    """ROS's 36 row-major pose covariance from a 3x3 (x, y, yaw) one; zeros where unknown."""
    out = np.zeros((6, 6))
    if cov is not None and np.all(np.isfinite(cov)):
        out[np.ix_(_IDX, _IDX)] = cov
    return out.reshape(36)


def map_to_odom(pose: np.ndarray, odom: np.ndarray) -> np.ndarray:
    """T_map_odom = T_map_base * T_odom_base^-1 (planar x, y, yaw)."""
    return se2.compose(pose, se2.inverse(odom))


@dataclass
class RosOutputs:
    """Builds the messages of one run; ``frames`` name the tf frames."""

    m: Messages
    features: list[MapFeature]
    frames: Frames = field(default_factory=Frames)
    offset_flag: float = 0.05  # m
    path_period: float = 1.0  # s of data between Path messages
    path_poses: int | None = None  # the last detections a Path shows (None: all)

    def __post_init__(self) -> None:
        self._path: deque[tuple[int, np.ndarray]] = deque(maxlen=self.path_poses)
        self._last_path: float | None = None
        self._offsets: dict[str, tuple[MapFeature, float]] = {}
        self._flagged: frozenset[str] = frozenset()
        self._changed = False

    # -- per scan ---------------------------------------------------------------------------
    def scan(
        self,
        t: float,
        pose: np.ndarray,
        cov: np.ndarray | None,
        odom: np.ndarray,
        detection: Detection | None = None,
    ) -> list[tuple[str, int, Any]]:
        """The messages for one scan at time ``t`` (s): (stream, time ns, message)."""
        m, f, t_ns = self.m, self.frames, ns(t)
        out: list[tuple[str, int, Any]] = [("pose", t_ns, self.pose(t_ns, pose, cov))]
        mo = map_to_odom(pose, odom)
        tf = m.transform(t_ns, f.map, f.odom, (float(mo[0]), float(mo[1]), 0.0), yaw_quat(float(mo[2])))
        out.append(("tf", t_ns, m.tf([tf])))
        if detection is not None:
            self._path.append((t_ns, np.asarray(pose, float).copy()))
            out.append(("associations", t_ns, self.associations(t_ns, detection)))
        if self._last_path is None or t - self._last_path >= self.path_period:
            self._last_path = t
            out.append(("path", t_ns, self.path(t_ns, pose)))
        if self._changed:
            self._changed = False
            out.append(("flagged", t_ns, self.flagged(t_ns)))
        return out

    def finish(self, t: float, pose: np.ndarray) -> list[tuple[str, int, Any]]:
        """The last Path and the final flagged walls."""
        t_ns = ns(t)
        return [("path", t_ns, self.path(t_ns, pose)), ("flagged", t_ns, self.flagged(t_ns))]

    def keyframe_done(self, kf: Keyframe) -> None:
        """Learn the walls' estimated offsets from a keyframe that left the horizon."""
        for a, off in zip(kf.assocs, kf.offset or [None] * len(kf.assocs), strict=True):
            if off is not None:
                self._offsets[a.feature.iri] = (a.feature, float(off))
        flagged = frozenset(k for k, (_, off) in self._offsets.items() if abs(off) > self.offset_flag)
        if flagged != self._flagged:
            self._flagged, self._changed = flagged, True

    # -- messages ---------------------------------------------------------------------------
    def pose(self, t_ns: int, pose: np.ndarray, cov: np.ndarray | None) -> Any:
        types = self.m.T
        return types["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=self.m.header(t_ns, self.frames.map, "pose"),
            pose=types["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.m.pose2d(pose), covariance=covariance6(cov)
            ),
        )

    def path(self, t_ns: int, pose: np.ndarray) -> Any:
        types, m = self.m.T, self.m
        items = [*self._path, (t_ns, np.asarray(pose, float))]
        poses = [
            types["geometry_msgs/msg/PoseStamped"](
                header=m.header(s, self.frames.map, "path-pose"), pose=m.pose2d(p)
            )
            for s, p in items
        ]
        return types["nav_msgs/msg/Path"](header=m.header(t_ns, self.frames.map, "path"), poses=poses)

    def map_markers(self, t_ns: int) -> Any:
        groups: dict[str, list[np.ndarray]] = {"walls": [], "glass": [], "off": [], "columns": []}
        corners = []
        for f in self.features:
            if f.kind == "corner":
                if f.perceivable:
                    corners.append(np.asarray(f.geometry.coords[0][:2]))
                continue
            line = np.asarray((f.geometry.exterior if f.kind == "column" else f.geometry).coords)[:, :2]
            key = (
                "glass"
                if f.glass
                else ("off" if not f.perceivable else ("columns" if f.kind == "column" else "walls"))
            )
            groups[key] += _pairs(line)
        colours = {
            "walls": (0.2, 0.2, 0.2, 1.0),
            "glass": (0.45, 0.7, 1.0, 0.8),
            "off": (0.6, 0.6, 0.6, 0.35),
            "columns": (0.12, 0.47, 0.71, 1.0),
        }
        markers = [
            self._lines(t_ns, "map/" + k, 0, pts, colours[k], 0.05) for k, pts in groups.items() if pts
        ]
        if corners:
            markers.append(self._spheres(t_ns, "map/corners", 0, corners, (0.58, 0.4, 0.74, 1.0), 0.12))
        return self.m.T["visualization_msgs/msg/MarkerArray"](markers=markers)

    def associations(self, t_ns: int, d: Detection) -> Any:
        matched, seen, points, sight = [], [], [], []
        for a in d.assocs:
            if a.kind == "wall":
                matched += [a.target[0], a.target[1]]
                seg = se2.from_frame(d.pose, np.asarray(a.detected))
                seen += [seg[0], seg[-1]]
                sight += [d.pose[:2], seg.mean(axis=0)]
            else:
                points.append(np.asarray(a.target))
                sight += [d.pose[:2], np.asarray(a.target)]
        markers = [self._delete_all(t_ns)]
        markers.append(self._lines(t_ns, "associations/map", 0, matched, (0.1, 0.8, 0.2, 1.0), 0.08))
        markers.append(self._lines(t_ns, "associations/scan", 0, seen, (1.0, 0.55, 0.0, 1.0), 0.04))
        markers.append(self._lines(t_ns, "associations/sight", 0, sight, (0.5, 0.5, 0.5, 0.5), 0.01))
        markers.append(self._spheres(t_ns, "associations/points", 0, points, (0.1, 0.8, 0.2, 1.0), 0.2))
        return self.m.T["visualization_msgs/msg/MarkerArray"](markers=markers)

    def flagged(self, t_ns: int) -> Any:
        markers = [self._delete_all(t_ns)]
        for i, k in enumerate(sorted(self._flagged)):
            f, off = self._offsets[k]
            line = np.asarray(f.geometry.coords)[:, :2]
            markers.append(self._lines(t_ns, "flagged/walls", i, _pairs(line), (0.9, 0.1, 0.1, 1.0), 0.1))
            mid = line.mean(axis=0)
            markers.append(
                self.m.make(
                    _MARKER,
                    header=self.m.header(t_ns, self.frames.map, "marker"),
                    ns="flagged/labels",
                    id=i,
                    type=TEXT,
                    pose=self.m.pose(float(mid[0]), float(mid[1]), 0.5, (0.0, 0.0, 0.0, 1.0)),
                    scale=self.m.T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.4),
                    color=_rgba(self.m, (0.9, 0.1, 0.1, 1.0)),
                    text=f"{f.global_id} {off * 100:+.0f} cm",
                )
            )
        return self.m.T["visualization_msgs/msg/MarkerArray"](markers=markers)

    # -- markers ----------------------------------------------------------------------------
    def _marker(self, t_ns: int, ns_: str, i: int, kind: int, pts: list, rgba: tuple, width: float) -> Any:
        m = self.m
        return m.make(
            _MARKER,
            header=m.header(t_ns, self.frames.map, "marker"),
            ns=ns_,
            id=i,
            type=kind,
            pose=m.pose(0.0, 0.0, 0.0, (0.0, 0.0, 0.0, 1.0)),
            scale=m.T["geometry_msgs/msg/Vector3"](x=width, y=width, z=width),
            color=_rgba(m, rgba),
            points=[m.point(p[0], p[1]) for p in pts],
        )

    def _lines(self, t_ns: int, ns_: str, i: int, pts: list, rgba: tuple, width: float) -> Any:
        return self._marker(t_ns, ns_, i, LINE_LIST, pts, rgba, width)

    def _spheres(self, t_ns: int, ns_: str, i: int, pts: list, rgba: tuple, size: float) -> Any:
        return self._marker(t_ns, ns_, i, SPHERE_LIST, pts, rgba, size)

    def _delete_all(self, t_ns: int) -> Any:
        return self.m.make(_MARKER, header=self.m.header(t_ns, self.frames.map, "marker"), action=DELETEALL)


def _pairs(line: np.ndarray) -> list[np.ndarray]:
    """A polyline as LINE_LIST point pairs."""
    return [p for a, b in itertools.pairwise(line) for p in (a, b)]


def _rgba(m: Messages, c: tuple) -> Any:
    return m.T["std_msgs/msg/ColorRGBA"](r=c[0], g=c[1], b=c[2], a=c[3])
