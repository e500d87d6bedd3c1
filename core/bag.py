"""Bag replay through rosbags' AnyReader: ROS1 ``.bag``, ROS2 sqlite3 and mcap alike.

Odometry is read first (it is small) so each scan gets the odometry pose interpolated at its
own stamp; scans are then streamed. The laser mount comes from ``/tf_static`` (composed up to
the odometry's child frame) or from the caller; an upside-down mount (roll = pi) becomes a
mirroring 2x3 affine map, so beams land on the correct side of the robot.

Bags from real robots are read as they come, with a one-line warning each (``warn``, by default
the ``bimloc.bag`` logger, which prints to stderr): a topic with several publishers of
different types is read from those of the expected type; scan stamps that go backwards or
repeat, gaps, time jumps and scans outside the odometry's time span are reported and the run
goes on (odometry is held at the ends of its track).
"""

from __future__ import annotations

import logging
import sqlite3
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bimloc.core.errors import BimlocError

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
GAP_FACTOR = 5.0  # a scan later than this many typical scan periods is a gap
JUMP_S = 60.0  # ... later than this many seconds is a time jump
_LOG = logging.getLogger("bimloc.bag")


@dataclass(frozen=True, slots=True)
class Sensor:
    """The laser in the base frame: a 2x3 affine mount (mirrored when upside down) and limits."""

    mount: np.ndarray  # (2, 3): sensor point -> base point, metres
    angle_min: float  # rad, sensor frame
    angle_max: float  # rad
    range_min: float  # m
    range_max: float  # m

    @property
    def origin(self) -> np.ndarray:
        return self.mount[:, 2]


@dataclass(frozen=True, slots=True)
class Scan:
    """One LaserScan as the localizer and SLAM read it, with the odometry at its stamp."""

    index: int
    stamp: float  # seconds
    ranges: np.ndarray  # (B,) m as in the message: +inf / NaN / -inf kept (REP-117)
    angles: np.ndarray  # (B,) rad, beam angles in the sensor frame
    odom: np.ndarray  # odometry pose (x, y, yaw) interpolated at ``stamp``


def _errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1ReaderError
    from rosbags.rosbag2 import ReaderError as Ros2ReaderError

    return (
        AnyReaderError,
        Ros1ReaderError,
        Ros2ReaderError,
        sqlite3.DatabaseError,
        struct.error,
        EOFError,
        ValueError,
        KeyError,
        IndexError,
    )


def stamp(header) -> float:
    """A ROS header's stamp in seconds."""
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def yaw(q) -> float:
    """The yaw (rad) of a quaternion message."""
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def _matrix(tr) -> np.ndarray:
    """4x4 homogeneous matrix of a geometry_msgs/Transform."""
    x, y, z, w = tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [tr.translation.x, tr.translation.y, tr.translation.z]
    return T


def odom_at(times: np.ndarray, poses: np.ndarray, t: float) -> np.ndarray:
    """Odometry pose at time ``t`` from a track (``poses``' yaw unwrapped), interpolated between
    the two samples around ``t`` and held at the ends. The live node uses this too, so a scan
    gets the same odometry live as in replay once the sample after it has arrived."""
    x = np.interp(t, times, poses[:, 0])
    y = np.interp(t, times, poses[:, 1])
    yaw = np.interp(t, times, poses[:, 2])
    return np.array([x, y, (yaw + np.pi) % (2 * np.pi) - np.pi])


def mount_from_transforms(transforms: list, laser_frame: str, base_frame: str) -> np.ndarray | None:
    """The 2x3 laser -> base mount from geometry_msgs/TransformStamped messages, composing the
    chain of parent frames (the first transform seen for a frame wins); None if there is none."""
    if laser_frame in ("", base_frame):
        return mount_from_pose(0.0, 0.0, 0.0)
    edges: dict[str, tuple[str, np.ndarray]] = {}
    for tr in transforms:
        edges.setdefault(
            tr.child_frame_id.lstrip("/"), (tr.header.frame_id.lstrip("/"), _matrix(tr.transform))
        )
    frame, T = laser_frame.lstrip("/"), np.eye(4)
    for _ in range(32):
        if frame == base_frame.lstrip("/"):
            return planar(T)
        if frame not in edges:
            return None
        parent, M = edges[frame]
        T, frame = M @ T, parent
    return None


def beam_angles(msg, cache: dict) -> np.ndarray:
    """Beam angles (sensor frame) of a sensor_msgs/LaserScan, shared by scans of one layout."""
    key = (float(msg.angle_min), float(msg.angle_increment), len(msg.ranges))
    if key not in cache:
        cache[key] = key[0] + key[1] * np.arange(key[2])
    return cache[key]


def mount_from_pose(x: float, y: float, yaw: float, upside_down: bool = False) -> np.ndarray:
    """2x3 affine sensor -> base map from flags; upside down = rolled by pi (y mirrored)."""
    c, s = np.cos(yaw), np.sin(yaw)
    m = np.array([[c, -s, x], [s, c, y]])
    if upside_down:
        m[:, 1] *= -1
    return m


def planar(T: np.ndarray) -> np.ndarray:
    """The 2x3 affine map of a 3D sensor -> base transform for a horizontal scan plane."""
    return np.concatenate([T[:2, :2], T[:2, 3:4]], axis=1)


class BagReplay:
    """One bag opened for replay: the sensor, the odometry track and the scans."""

    def __init__(
        self,
        path: str | Path,
        scan_topic: str = "/scan",
        odom_topic: str = "/odom",
        mount: np.ndarray | None = None,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        self.warnings: list[str] = []
        self._warn_to = warn
        if not self.path.exists():
            raise BimlocError("bag not found", self.path)
        self.scan_topic, self.odom_topic = scan_topic, odom_topic
        try:
            self.reader = AnyReader([self.path])
            self.reader.open()
        except _errors() as exc:
            raise BimlocError(f"cannot read bag (truncated or not a ROS bag?): {exc}", self.path) from None
        topics = {c.topic: c.msgtype for c in self.reader.connections}
        self._scan_conns = self._connections(scan_topic, SCAN_TYPE, topics)
        self._odom_conns = self._connections(odom_topic, ODOM_TYPE, topics)
        self.count = sum(c.msgcount for c in self._scan_conns)
        self.odom_times, self.odom_poses, base = self._odometry()
        self.base_frame = base
        self._first = self._first_scan()
        self.laser_frame = self._first.header.frame_id
        m = mount if mount is not None else self._tf_mount(topics)
        self.sensor = Sensor(
            m,
            float(self._first.angle_min),
            float(self._first.angle_max),
            float(self._first.range_min),
            float(self._first.range_max),
        )
        # s between beams of one scan (a spinning scanner's sweep): 0 for an instantaneous scan
        self.time_increment = float(self._first.time_increment)
        self.duration = float(self.reader.duration) * 1e-9

    def warn(self, message: str) -> None:
        """One warning line about this bag (kept in ``warnings`` too)."""
        self.warnings.append(message)
        if self._warn_to is not None:
            self._warn_to(message)
        else:
            _LOG.warning("bimloc: warning: %s: %s", self.path, message)

    def _connections(self, topic: str, want: str, topics: dict[str, str]) -> list:
        """The topic's connections of type ``want``; publishers of other types are skipped with
        a warning, and only a topic with none of that type is refused."""
        conns = [c for c in self.reader.connections if c.topic == topic]
        if not conns:
            raise BimlocError(
                f"no topic {topic} in the bag (topics: {', '.join(sorted(topics)) or 'none'})", self.path
            )
        match = [c for c in conns if c.msgtype == want]
        if not match:
            raise BimlocError(f"topic {topic} has type {conns[0].msgtype}, expected {want}", self.path)
        if len(match) < len(conns):
            others = sorted({c.msgtype for c in conns if c.msgtype != want})
            self.warn(
                f"topic {topic} has {len(conns)} publishers; reading the {len(match)} of type {want}, "
                f"skipping {', '.join(others)}"
            )
        return match

    def close(self) -> None:
        self.reader.close()

    def __enter__(self) -> BagReplay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _messages(self, conns: list) -> Iterator:
        try:
            for conn, _t, raw in self.reader.messages(connections=conns):
                yield self.reader.deserialize(raw, conn.msgtype)
        except _errors() as exc:
            raise BimlocError(
                f"bag is truncated or corrupt ({type(exc).__name__}: {exc})", self.path
            ) from None

    def _odometry(self) -> tuple[np.ndarray, np.ndarray, str]:
        times, poses, base = [], [], "base_link"
        for msg in self._messages(self._odom_conns):
            p = msg.pose.pose
            times.append(stamp(msg.header))
            poses.append((p.position.x, p.position.y, yaw(p.orientation)))
            base = msg.child_frame_id or base
        if not times:
            raise BimlocError(f"topic {self.odom_topic} has no messages", self.path)
        t, p = np.array(times), np.array(poses)
        order = np.argsort(t, kind="stable")
        t, p = t[order], p[order]
        p[:, 2] = np.unwrap(p[:, 2])
        # column-major: odom_at interpolates each column, and a strided column would be copied
        # whole on every call (the track has a sample per odometry message)
        return t, np.asfortranarray(p), base

    def _first_scan(self):
        for msg in self._messages(self._scan_conns):
            return msg
        raise BimlocError(f"topic {self.scan_topic} has no messages", self.path)

    def _tf_mount(self, topics: dict[str, str]) -> np.ndarray:
        """sensor -> base from /tf_static (and /tf), composing the chain of parent frames."""
        conns = [
            c for c in self.reader.connections if c.topic in ("/tf_static", "/tf") and c.msgtype == TF_TYPE
        ]
        transforms = [tr for msg in self._messages(conns) for tr in msg.transforms]
        m = mount_from_transforms(transforms, self.laser_frame, self.base_frame)
        if m is None:
            raise BimlocError(
                f"no transform from laser frame {self.laser_frame!r} to base frame {self.base_frame!r} in /tf_static; "
                "pass the mount with --laser-pose X Y YAW [--laser-upside-down]",
                self.path,
            )
        return m

    def odom_at(self, t: float) -> np.ndarray:
        """Odometry pose at time t, interpolated (held at the ends)."""
        return odom_at(self.odom_times, self.odom_poses, t)

    def scans(self) -> Iterator[Scan]:
        """The scans in bag order, each with its odometry; stamp trouble is warned (:class:`StampCheck`)."""
        cache: dict[tuple[float, float, int], np.ndarray] = {}
        check = StampCheck(self.warn, (float(self.odom_times[0]), float(self.odom_times[-1])))
        for i, msg in enumerate(self._messages(self._scan_conns)):
            t = stamp(msg.header)
            check.see(i, t)
            yield Scan(i, t, np.asarray(msg.ranges, dtype=float), beam_angles(msg, cache), self.odom_at(t))
        check.finish()


class StampCheck:
    """Watches a stream of scan stamps for what real recordings contain: stamps that go back
    or repeat, gaps (``GAP_FACTOR`` typical periods), time jumps (``JUMP_S``) and stamps outside
    the odometry's span. The first of each kind is warned with where it is, the count at the end."""

    def __init__(self, warn: Callable[[str], None], odom_span: tuple[float, float]) -> None:
        self.warn, self.span = warn, odom_span
        self.last: float | None = None
        self.periods: list[float] = []
        self._typical: float | None = None  # median of ``periods`` (they stop growing at 50)
        self.counts: dict[str, int] = {}

    def _note(self, kind: str, message: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if self.counts[kind] == 1:
            self.warn(message)

    def see(self, index: int, t: float) -> None:
        """Check scan ``index``'s stamp ``t`` (s) against the odometry's span and the stamps before it,
        noting what is off (said once per kind; :meth:`finish` gives the totals)."""
        if not self.span[0] - 1.0 <= t <= self.span[1] + 1.0:
            self._note(
                "outside", f"scan {index} at {t:.3f} s is outside the odometry's span; odometry held there"
            )
        if self.last is not None:
            dt = t - self.last
            typical = self._typical
            if dt <= 0:
                self._note("order", f"scan {index}: stamp goes back or repeats ({dt * 1e3:+.1f} ms)")
            elif dt > JUMP_S:
                self._note("jump", f"scan {index}: time jumps by {dt:.1f} s")
            elif typical is not None and dt > GAP_FACTOR * typical:
                self._note("gap", f"scan {index}: no scan for {dt:.2f} s (typically {typical:.3f} s)")
            elif len(self.periods) < 50:
                self.periods.append(dt)
                self._typical = float(np.median(self.periods))
        self.last = t if self.last is None else max(self.last, t)

    def finish(self) -> None:
        """Warn with the totals of every kind of stamp problem seen more than once."""
        names = {"order": "stamps going back or repeating", "gap": "gaps", "jump": "time jumps",
                 "outside": "scans outside the odometry's span"}  # fmt: skip
        for kind, n in self.counts.items():
            if n > 1:
                self.warn(f"{n} {names[kind]} in all")
