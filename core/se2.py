"""Planar rigid transforms as (..., 3) arrays [x, y, yaw], vectorised over leading axes. One
convention for every layer that moves poses (localizer, mapping): a pose maps body -> parent,
yaw in radians counter-clockwise. Plain numpy: per scan this is cheaper than a GTSAM round trip."""

from __future__ import annotations

import math

import numpy as np

Pose = np.ndarray  # shape (..., 3): x, y, yaw


def wrap(a: np.ndarray | float) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def compose(a: Pose, b: Pose) -> Pose:
    """a ⊕ b: b expressed in a's frame, taken to a's parent frame."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.ndim == 1 and b.ndim == 1:  # the localizer's per-scan case: plain floats are ~5x faster
        c, s = math.cos(a[2]), math.sin(a[2])
        yaw = (a[2] + b[2] + math.pi) % (2 * math.pi) - math.pi
        return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], yaw])
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: Pose) -> Pose:
    a = np.asarray(a, float)
    if a.ndim == 1:
        c, s = math.cos(a[2]), math.sin(a[2])
        return np.array(
            [-c * a[0] - s * a[1], s * a[0] - c * a[1], (math.pi - a[2]) % (2 * math.pi) - math.pi]
        )
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap(-a[..., 2])], axis=-1)


def between(a: Pose, b: Pose) -> Pose:
    """a⁻¹ ⊕ b: the motion from a to b in a's frame."""
    return compose(inverse(a), b)


def to_frame(pose: Pose, points: np.ndarray) -> np.ndarray:
    """Parent-frame points (..., 2) into the frame of one ``pose`` (3,)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(points, dtype=float) - pose[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def from_frame(pose: Pose, points: np.ndarray) -> np.ndarray:
    """Points (..., 2) in the frame of one ``pose`` (3,) into the parent frame."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    p = np.asarray(points, dtype=float)
    return np.stack(
        [pose[0] + c * p[..., 0] - s * p[..., 1], pose[1] + s * p[..., 0] + c * p[..., 1]], axis=-1
    )
