"""Recordings from ROS bags as :class:`ScanSequence` (the CARMEN reader is
:mod:`bimloc.mapping.carmen`). Bags are replayed through the shared reader
(:mod:`bimloc.core.bag`), so tf extrinsics, upside-down mounts and REP-117 ranges are handled
once, for the localizer and the mapping alike."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bimloc.core import se2
from bimloc.core.errors import BimlocError
from bimloc.mapping.scans import ScanSequence


def interp_pose(t: np.ndarray, times: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Poses (x, y, yaw) at times ``t``, interpolated linearly between ``poses`` at ``times``
    (yaw unwrapped first, so a turn through +-pi does not swing the other way)."""
    yaw = np.unwrap(poses[:, 2])
    out = np.stack(
        [np.interp(t, times, poses[:, 0]), np.interp(t, times, poses[:, 1]), np.interp(t, times, yaw)], 1
    )
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out


def _base_bearings(mount: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Beam directions in the base frame through a 2x3 (possibly mirroring) mount."""
    v = mount[:, :2] @ np.stack([np.cos(angles), np.sin(angles)])
    return np.arctan2(v[1], v[0])


def from_bag(path: str | Path, scan_topic: str = "/scan", odom_topic: str = "/odom") -> ScanSequence:
    """Scans and odometry of a ROS1/ROS2 bag (no reference trajectory)."""
    from bimloc.core.bag import BagReplay

    with BagReplay(path, scan_topic=scan_topic, odom_topic=odom_topic) as bag:
        stamps, odom, ranges = [], [], []
        angles = None
        for s in bag.scans():
            if angles is None:
                angles = s.angles
            elif len(s.angles) != len(angles):
                raise BimlocError(
                    f"scan {s.index} has {len(s.angles)} beams, the first had {len(angles)}", path
                )
            stamps.append(s.stamp)
            odom.append(s.odom)
            ranges.append(s.ranges)
        sensor = bag.sensor
        dt = bag.time_increment
        twist = _twist(bag, np.asarray(stamps)) if dt != 0 and angles is not None else None
    if angles is None:
        raise BimlocError("the bag has no scans", path)
    r = np.asarray(ranges, float)
    r[(r < sensor.range_min) | (r > sensor.range_max)] = np.inf  # REP-117: out of range = no return
    return ScanSequence(
        stamps=np.asarray(stamps),
        odom=np.asarray(odom),
        ranges=r,
        angles=_base_bearings(sensor.mount, angles),
        laser=np.array([*sensor.origin, 0.0]),
        max_range=float(sensor.range_max),
        source=str(path),
        beam_time=None if twist is None else dt * np.arange(len(angles)),
        twist=twist,
    )


def _twist(bag, stamps: np.ndarray, half: float = 0.05) -> np.ndarray:
    """Base velocity (base frame) at each stamp from the odometry track, over +-``half`` s."""
    a = np.array([bag.odom_at(t - half) for t in stamps])
    b = np.array([bag.odom_at(t + half) for t in stamps])
    span = np.array(
        [max(min(t + half, bag.odom_times[-1]) - max(t - half, bag.odom_times[0]), 1e-6) for t in stamps]
    )
    return se2.between(a, b) / span[:, None]
