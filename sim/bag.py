"""Writing a :class:`SimRun` as a ROS bag (ROS1 ``.bag``, ROS2 sqlite3 or ROS2 mcap) with rosbags.

Topics: ``/scan`` (sensor_msgs/LaserScan, frame ``laser``), ``/odom`` (nav_msgs/Odometry,
``odom -> base_link``), ``/tf`` (``odom -> base_link``), ``/tf_static`` (``base_link -> laser``,
latched / transient-local), ``/ground_truth`` (nav_msgs/Odometry, ``map -> base_link``).
Connection message definitions and md5sums / RIHS01 hashes come from rosbags' typestores
(ROS1 Noetic, ROS2 Jazzy), so the bags play in rosbag / ros2 bag. A bag is written into a
hidden temporary path beside the target and renamed into place: nothing half-written remains.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from bimloc.errors import BimlocError
from bimloc.sim import sensor
from bimloc.sim.scenario import SimRun

FORMATS = ("ros1", "ros2-sqlite3", "mcap")
TOPICS = {
    "scan": ("/scan", "sensor_msgs/msg/LaserScan"),
    "odom": ("/odom", "nav_msgs/msg/Odometry"),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
    "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage"),
    "truth": ("/ground_truth", "nav_msgs/msg/Odometry"),
}
FRAMES = {"map": "map", "odom": "odom", "base": "base_link"}
_ZERO = QosTime(0, 0)
_LATCHED = Qos(
    QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, _ZERO, _ZERO,
    QosLiveliness.AUTOMATIC, _ZERO, False,
)  # fmt: skip


def typestore(fmt: str) -> Typestore:
    """The typestore for a format; ROS1 Noetic's lacks tf2_msgs/TFMessage, so it is registered."""
    if fmt == "ros1":
        ts = get_typestore(Stores.ROS1_NOETIC)
        if "tf2_msgs/msg/TFMessage" not in ts.types:
            ts.register(
                get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
            )
        return ts
    return get_typestore(Stores.ROS2_JAZZY)


class _Msgs:
    """Builds messages for one typestore (ROS1 headers carry ``seq``, ROS2's do not)."""

    def __init__(self, ts: Typestore, ros1: bool) -> None:
        self.ts, self.ros1 = ts, ros1
        self.T = ts.types
        self.seq: dict[str, int] = {}

    def header(self, t_ns: int, frame: str, stream: str) -> Any:
        stamp = self.T["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        if self.ros1:
            n = self.seq[stream] = self.seq.get(stream, -1) + 1
            return self.T["std_msgs/msg/Header"](seq=n, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def pose(self, x: float, y: float, z: float, q: tuple[float, float, float, float]) -> Any:
        return self.T["geometry_msgs/msg/Pose"](
            position=self.T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def transform(
        self, t_ns: int, parent: str, child: str, xyz: tuple[float, ...], q: tuple[float, ...]
    ) -> Any:
        tf = self.T["geometry_msgs/msg/Transform"](
            translation=self.T["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        return self.T["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_ns, parent, f"tf:{parent}"), child_frame_id=child, transform=tf
        )

    def tf(self, transforms: list[Any]) -> Any:
        return self.T["tf2_msgs/msg/TFMessage"](transforms=transforms)

    def odometry(
        self, t_ns: int, frame: str, pose: np.ndarray, twist: np.ndarray, cov: np.ndarray, stream: str
    ) -> Any:
        T = self.T
        vec = T["geometry_msgs/msg/Vector3"]
        return T["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, frame, stream),
            child_frame_id=FRAMES["base"],
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(float(pose[0]), float(pose[1]), 0.0, yaw_quat(float(pose[2]))), covariance=cov
            ),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](
                    linear=vec(x=float(twist[0]), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(twist[1]))
                ),
                covariance=cov,
            ),
        )

    def scan(self, t_ns: int, ranges: np.ndarray, run: SimRun) -> Any:
        lid = run.config.lidar
        return self.T["sensor_msgs/msg/LaserScan"](
            header=self.header(t_ns, lid.frame_id, "scan"),
            angle_min=run.angle_min,
            angle_max=run.angle_min + run.angle_increment * (len(ranges) - 1),
            angle_increment=run.angle_increment,
            time_increment=0.0,
            scan_time=1.0 / lid.rate,
            range_min=lid.range_min,
            range_max=lid.range_max,
            ranges=ranges,
            intensities=np.zeros(0, np.float32),
        )


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2)))


def _ns(t: float) -> int:
    return round(t * 1e9)


def _covariance(var_xy: float, var_yaw: float) -> np.ndarray:
    cov = np.zeros(36)
    cov[[0, 7]] = var_xy
    cov[[14, 21, 28]] = 1e6  # z, roll, pitch: not measured by a planar robot
    cov[35] = var_yaw
    return cov


def messages(run: SimRun, m: _Msgs) -> Iterator[tuple[str, int, Any]]:
    """(stream, time ns, message) for every message of the run, in time order per stream."""
    lid = run.config.lidar
    t0 = _ns(run.times[0])
    mount = m.transform(
        t0, FRAMES["base"], lid.frame_id, lid.mount_xyz, sensor.quat_from_rpy(*sensor.mount_rpy(lid))
    )
    yield "tf_static", t0, m.tf([mount])
    od = run.config.odometry
    odom_cov = _covariance(od.sigma_xy**2 + 1e-6, od.sigma_yaw**2 + 1e-6)
    truth_cov = _covariance(1e-9, 1e-9)
    for i, t in enumerate(run.times):
        ns = _ns(t)
        yield "odom", ns, m.odometry(ns, FRAMES["odom"], run.odom[i], run.odom_twist[i], odom_cov, "odom")
        x, y, th = run.odom[i]
        yield "tf", ns, m.tf([m.transform(ns, FRAMES["odom"], FRAMES["base"], (x, y, 0.0), yaw_quat(th))])
        yield "truth", ns, m.odometry(ns, FRAMES["map"], run.truth[i], run.truth_twist[i], truth_cov, "truth")
    for i, t in enumerate(run.scan_times):
        ns = _ns(t)
        yield "scan", ns, m.scan(ns, run.ranges[i], run)


def _atomic(path: Path, overwrite: bool, write: Callable[[Path], None]) -> None:
    """Write to a hidden sibling, then rename over ``path`` (a file or a bag directory)."""
    if path.exists() and not overwrite:
        raise BimlocError("output exists (pass --force to replace it)", path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        write(tmp / path.name)
        old = tmp / ".old"
        if path.exists():
            path.rename(old)
        try:
            (tmp / path.name).rename(path)
        except OSError:
            if old.exists():
                old.rename(path)  # put the previous bag back
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_bag(run: SimRun, path: str | Path, fmt: str = "ros1", overwrite: bool = False) -> Path:
    """Write ``run`` as a bag: ``ros1`` (a ``.bag`` file), ``ros2-sqlite3`` or ``mcap`` (a ROS2 bag
    directory, rosbag2 metadata version 9). Returns the path written."""
    if fmt not in FORMATS:
        raise BimlocError(f"unknown bag format {fmt!r} (use one of {', '.join(FORMATS)})")
    path = Path(path)
    ts = typestore(fmt)
    ros1 = fmt == "ros1"
    m = _Msgs(ts, ros1)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    items = sorted(messages(run, m), key=lambda x: x[1])  # stable: same-time order kept

    def _write(target: Path) -> None:
        if ros1:
            from rosbags.rosbag1 import Writer as Ros1Writer

            with Ros1Writer(target) as w:
                conns = {
                    k: w.add_connection(
                        topic,
                        typ,
                        typestore=ts,
                        callerid="/bimloc_sim",
                        latching=1 if k == "tf_static" else None,
                    )
                    for k, (topic, typ) in TOPICS.items()
                }
                for k, ns, msg in items:
                    w.write(conns[k], ns, ser(msg, TOPICS[k][1]))
            return
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Ros2Writer

        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        with Ros2Writer(target, version=9, storage_plugin=plugin) as w:
            conns = {
                k: w.add_connection(
                    topic, typ, typestore=ts, offered_qos_profiles=[_LATCHED] if k == "tf_static" else ()
                )
                for k, (topic, typ) in TOPICS.items()
            }
            for k, ns, msg in items:
                w.write(conns[k], ns, ser(msg, TOPICS[k][1]))

    _atomic(path, overwrite, _write)
    return path
