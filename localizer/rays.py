"""Vectorised ray / segment intersection: the one geometric primitive behind visibility
prediction (and the tests' synthetic scans)."""

from __future__ import annotations

import numpy as np


def ray_hits(origin: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance along each ray (unit ``directions``, (m, 2)) from ``origin`` to the nearest of
    the segments ``a[k] -> b[k]`` ((k, 2) each); ``inf`` where a ray hits nothing."""
    if len(a) == 0:
        return np.full(len(directions), np.inf)
    e = b - a  # (k, 2)
    w = a - origin  # (k, 2)
    dx, dy = directions[:, 0:1], directions[:, 1:2]  # (m, 1)
    den = dx * e[:, 1] - dy * e[:, 0]  # (m, k)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
        u = (w[:, 0] * dy - w[:, 1] * dx) / den
    ok = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    return np.where(ok, t, np.inf).min(axis=1)


def first_hits(
    origin: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each ray: distance to the first segment hit (``inf`` if none), that segment's index
    (-1 if none) and where along it the hit lies (0..1)."""
    m = len(directions)
    if len(a) == 0:
        return np.full(m, np.inf), np.full(m, -1), np.zeros(m)
    e = b - a
    w = a - origin
    dx, dy = directions[:, 0:1], directions[:, 1:2]
    den = dx * e[:, 1] - dy * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
        u = (w[:, 0] * dy - w[:, 1] * dx) / den
    t = np.where((np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf)
    k = np.argmin(t, axis=1)
    rows = np.arange(m)
    dist = t[rows, k]
    hit = np.isfinite(dist)
    return dist, np.where(hit, k, -1), np.where(hit, u[rows, k], 0.0)
