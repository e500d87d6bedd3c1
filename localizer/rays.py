"""Vectorised ray / segment intersection: the one geometric primitive behind visibility
prediction (and the tests' synthetic scans).

Visibility casts a fan of rays from one origin against every face the map query returned: a
30 m query on an open-plan storey returns hundreds of faces, and each ray can only hit the few
whose angular interval (seen from the origin) covers it. :func:`first_hits` therefore first
turns each face into the run of rays it subtends (angular culling: a sort of the ray angles and
a binary search per face end) and tests only those (ray, face) pairs. The answer is exactly the
brute-force one (:func:`first_hits_brute`, kept as the oracle): the runs are widened by a ray
at each end and the same exact test decides.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2 * np.pi


def ray_hits(origin: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance along each ray (unit ``directions``, (m, 2)) from ``origin`` to the nearest of
    the segments ``a[k] -> b[k]`` ((k, 2) each); ``inf`` where a ray hits nothing."""
    return first_hits(origin, directions, a, b)[0]


def _intersect(
    wx: np.ndarray, wy: np.ndarray, ex: np.ndarray, ey: np.ndarray, dx: np.ndarray, dy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameter ``t`` (``inf`` where no hit) and segment parameter ``u`` of each pair: ray
    direction (dx, dy) from the origin, segment start at origin + (wx, wy), direction (ex, ey)."""
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / den
        u = (wx * dy - wy * dx) / den
    return np.where((np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf), u


def first_hits_brute(
    origin: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray, max_range: float = np.inf
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`first_hits` by testing every ray against every segment ((m, k) arrays)."""
    m = len(directions)
    if len(a) == 0:
        return np.full(m, np.inf), np.full(m, -1), np.zeros(m)
    e, w = b - a, a - origin
    t, u = _intersect(w[:, 0], w[:, 1], e[:, 0], e[:, 1], directions[:, 0:1], directions[:, 1:2])
    k = np.argmin(t, axis=1)
    rows = np.arange(m)
    dist = t[rows, k]
    dist[dist > max_range] = np.inf
    hit = np.isfinite(dist)
    return dist, np.where(hit, k, -1), np.where(hit, u[rows, k], 0.0)


def _runs(sorted_angles: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and length, in the sorted ray order, of the rays whose angle lies in [lo, hi]
    (lo in [-pi, pi)), widened by one ray at each end; a run past +pi wraps to the start."""
    m = len(sorted_angles)
    i0 = np.maximum(np.searchsorted(sorted_angles, lo, "left") - 1, 0)
    i1 = np.minimum(np.searchsorted(sorted_angles, hi, "right") + 1, m)
    # the part beyond +pi continues at -pi
    j1 = np.where(hi > np.pi, np.minimum(np.searchsorted(sorted_angles, hi - TWO_PI, "right") + 1, m), 0)
    return np.concatenate([i0, np.zeros_like(j1)]), np.concatenate([i1 - i0, j1])


def _within(origin: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Indices of the segments that come within ``r`` of ``origin``."""
    e, w = b - a, origin - a
    u = np.clip((w * e).sum(axis=1) / np.maximum((e * e).sum(axis=1), 1e-18), 0.0, 1.0)
    return np.flatnonzero(np.hypot(*(w - u[:, None] * e).T) <= r)


def first_hits(
    origin: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray, max_range: float = np.inf
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each ray (unit ``directions``, (m, 2), from ``origin``): distance to the first of the
    segments ``a[k] -> b[k]`` it hits (``inf`` if none, or if beyond ``max_range``), that
    segment's index (-1 if none; the lowest index among equally near ones) and where along it
    the hit lies (0..1).

    Segments farther than ``max_range`` are dropped first (a hit within range lies on a segment
    within range), then only the rays within each segment's angular interval are tested (see
    the module docstring); the result equals :func:`first_hits_brute`."""
    m = len(directions)
    dist, seg, along = np.full(m, np.inf), np.full(m, -1), np.zeros(m)
    if np.isfinite(max_range) and len(a):
        keep = _within(origin, a, b, max_range)
        if not len(keep):
            return dist, seg, along
        dist, seg, along = first_hits(origin, directions, a[keep], b[keep])
        dist[dist > max_range] = np.inf
        hit = np.isfinite(dist)
        return dist, np.where(hit, keep[np.maximum(seg, 0)], -1), np.where(hit, along, 0.0)
    if len(a) == 0 or m == 0:
        return dist, seg, along
    ray_angle = np.arctan2(directions[:, 1], directions[:, 0])
    order = np.argsort(ray_angle, kind="stable")
    w, e = a - origin, b - a
    phi_a = np.arctan2(w[:, 1], w[:, 0])
    span = np.mod(np.arctan2(w[:, 1] + e[:, 1], w[:, 0] + e[:, 0]) - phi_a + np.pi, TWO_PI) - np.pi
    lo = phi_a + np.minimum(span, 0.0)
    hi = phi_a + np.maximum(span, 0.0)
    low = lo < -np.pi
    lo, hi = np.where(low, lo + TWO_PI, lo), np.where(low, hi + TWO_PI, hi)
    start, count = _runs(ray_angle[order], lo, hi)
    count = np.maximum(count, 0)
    k = np.tile(np.arange(len(a)), 2)
    pair_seg = np.repeat(k, count)
    offsets = np.arange(len(pair_seg)) - np.repeat(np.cumsum(count) - count, count)
    pair_ray = order[np.repeat(start, count) + offsets]
    d = directions[pair_ray]
    t, u = _intersect(w[pair_seg, 0], w[pair_seg, 1], e[pair_seg, 0], e[pair_seg, 1], d[:, 0], d[:, 1])
    hit = np.isfinite(t)
    pair_ray, pair_seg, t, u = pair_ray[hit], pair_seg[hit], t[hit], u[hit]
    if not len(t):
        return dist, seg, along
    best = np.lexsort((pair_seg, t, pair_ray))  # per ray: nearest first, then lowest index
    rays = pair_ray[best]
    first = best[np.r_[True, rays[1:] != rays[:-1]]]
    r = pair_ray[first]
    dist[r], seg[r], along[r] = t[first], pair_seg[first], u[first]
    return dist, seg, along
