"""Planar poses as (x, y, yaw) numpy arrays: the few operations the pipeline needs per scan,
without a GTSAM round trip (which costs more than the arithmetic)."""

from __future__ import annotations

import numpy as np

Pose = np.ndarray  # shape (3,): x, y, yaw (rad, counter-clockwise)


def wrap(a: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def compose(a: Pose, b: Pose) -> Pose:
    """a * b: b expressed in a's frame, taken to a's parent frame."""
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], float(wrap(a[2] + b[2]))])


def inverse(a: Pose) -> Pose:
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]])


def between(a: Pose, b: Pose) -> Pose:
    """a^-1 * b: the motion from a to b in a's frame."""
    return compose(inverse(a), b)


def to_frame(pose: Pose, points: np.ndarray) -> np.ndarray:
    """World points (n, 2) into the frame of ``pose``."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(points, dtype=float) - pose[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def from_frame(pose: Pose, points: np.ndarray) -> np.ndarray:
    """Points (n, 2) in the frame of ``pose`` into the world."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    p = np.asarray(points, dtype=float)
    return np.stack(
        [pose[0] + c * p[..., 0] - s * p[..., 1], pose[1] + s * p[..., 0] + c * p[..., 1]], axis=-1
    )
