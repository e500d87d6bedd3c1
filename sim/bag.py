"""Writing a :class:`SimRun` as a ROS bag (ROS1 ``.bag``, ROS2 sqlite3 or ROS2 mcap) with rosbags.

Topics: ``/scan`` (sensor_msgs/LaserScan, frame ``laser``), ``/odom`` (nav_msgs/Odometry,
``odom -> base_link``), ``/tf`` (``odom -> base_link``), ``/tf_static`` (``base_link -> laser``,
latched / transient-local), ``/ground_truth`` (nav_msgs/Odometry, ``map -> base_link``).
Connection message definitions and md5sums / RIHS01 hashes come from rosbags' typestores
(ROS1 Noetic, ROS2 Jazzy), so the bags play in rosbag / ros2 bag. A bag is written into a
hidden temporary path beside the target and renamed into place: nothing half-written remains.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from bimloc.core.rosbag import FORMATS, Messages, typestore, yaw_quat
from bimloc.core.rosbag import ns as _ns
from bimloc.core.rosbag import write_bag as _write_bag
from bimloc.sim import sensor
from bimloc.sim.scenario import SimRun

__all__ = ["FORMATS", "FRAMES", "TOPICS", "messages", "typestore", "write_bag", "yaw_quat"]
TOPICS = {
    "scan": ("/scan", "sensor_msgs/msg/LaserScan"),
    "odom": ("/odom", "nav_msgs/msg/Odometry"),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
    "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage"),
    "truth": ("/ground_truth", "nav_msgs/msg/Odometry"),
}
FRAMES = {"map": "map", "odom": "odom", "base": "base_link"}


class _Msgs(Messages):
    """The simulator's own messages: odometry and scans."""

    def odometry(
        self, t_ns: int, frame: str, pose: np.ndarray, twist: np.ndarray, cov: np.ndarray, stream: str
    ) -> Any:
        types = self.T
        vec = types["geometry_msgs/msg/Vector3"]
        return types["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, frame, stream),
            child_frame_id=FRAMES["base"],
            pose=types["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(float(pose[0]), float(pose[1]), 0.0, yaw_quat(float(pose[2]))), covariance=cov
            ),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](
                twist=types["geometry_msgs/msg/Twist"](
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
            time_increment=lid.time_increment,
            scan_time=1.0 / lid.rate,
            range_min=lid.range_min,
            range_max=lid.range_max,
            ranges=ranges,
            intensities=np.zeros(0, np.float32),
        )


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


def write_bag(run: SimRun, path: str | Path, fmt: str = "ros1", overwrite: bool = False) -> Path:
    """Write ``run`` as a bag: ``ros1`` (a ``.bag`` file), ``ros2-sqlite3`` or ``mcap`` (a ROS2 bag
    directory, rosbag2 metadata version 9). Returns the path written."""
    ts = typestore(fmt)
    items = messages(run, _Msgs(ts, fmt == "ros1"))
    return _write_bag(
        path, fmt, ts, TOPICS, items, latched=("tf_static",), callerid="/bimloc_sim", overwrite=overwrite
    )
