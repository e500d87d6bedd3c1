"""Scan -> line segments and L-shapes, by split-and-merge with weighted least squares.

Follows Pfister et al. (ICRA 2003): each beam's perpendicular variance depends on its range
noise, its bearing jitter and the incidence angle, and the line (rho, alpha) is the weighted
total-least-squares fit, with a covariance that goes straight into the factor's noise model.
Everything is in the robot's base frame: lines are ``x cos(alpha) + y sin(alpha) = rho`` with
``rho >= 0`` (the normal points from the robot to the line).

Corners and column faces come from L-shapes: two neighbouring segments that meet steeply.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from bimloc.localizer.config import ExtractConfig


@dataclass(frozen=True, slots=True)
class Segment:
    rho: float
    alpha: float  # normal angle in the base frame (rad)
    cov: np.ndarray  # 2x2 covariance of (rho, alpha)
    p1: np.ndarray  # endpoints on the fitted line, in scan order (base frame)
    p2: np.ndarray
    n_points: int
    first: int  # index range into the scan's valid points (for plots and refits)
    last: int

    @property
    def length(self) -> float:
        return float(np.hypot(*(self.p2 - self.p1)))


@dataclass(frozen=True, slots=True)
class LShape:
    point: np.ndarray  # intersection of the two legs (base frame)
    cov: np.ndarray  # 2x2 covariance of the point
    legs: tuple[int, int]  # indices into the segment list
    convex: bool  # the corner points towards the sensor (an outside corner, a column's edge)
    directions: np.ndarray  # (2, 2): unit vectors from the corner along each leg
    lengths: tuple[float, float]


@dataclass(frozen=True, slots=True)
class ScanFeatures:
    points: np.ndarray  # (n, 2) valid beam endpoints in the base frame, scan order
    segments: list[Segment]
    lshapes: list[LShape]


def scan_points(
    ranges: np.ndarray,
    angles: np.ndarray,
    mount: np.ndarray,
    range_min: float,
    range_max: float,
) -> np.ndarray:
    """Valid beam endpoints in the base frame. REP-117: +inf (nothing within range), -inf (too
    close) and NaN (no valid reading) are all dropped, as are readings outside the limits.
    ``mount`` is the 2x3 affine map sensor -> base (an upside-down laser mirrors the beams)."""
    r = np.asarray(ranges, dtype=float)
    ok = np.isfinite(r) & (r >= range_min) & (r <= range_max)
    r, a = r[ok], np.asarray(angles, dtype=float)[ok]
    local = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    return local @ mount[:, :2].T + mount[:, 2]


def _clusters(points: np.ndarray, origin: np.ndarray, cfg: ExtractConfig) -> list[tuple[int, int]]:
    """Runs of consecutive points without a range jump; [start, stop) index pairs."""
    if len(points) < 2:
        return []
    step = np.hypot(*(points[1:] - points[:-1]).T)
    r = np.hypot(*(points[1:] - origin).T)
    # allowed spacing grows with range: a wall at grazing incidence spreads its beams
    breaks = np.flatnonzero(step > cfg.break_distance + 0.03 * r) + 1
    edges = np.concatenate([[0], breaks, [len(points)]])
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges) if b - a >= cfg.min_points]


def _split(points: np.ndarray, lo: int, hi: int, cfg: ExtractConfig) -> list[tuple[int, int]]:
    """Iterative end-point fit: split [lo, hi) where a point is farthest from the chord."""
    out: list[tuple[int, int]] = []
    stack = [(lo, hi)]
    while stack:
        a, b = stack.pop()
        if b - a < cfg.min_points:
            continue
        p = points[a:b]
        chord = p[-1] - p[0]
        norm = np.hypot(*chord)
        if norm < 1e-9:
            continue
        d = np.abs(chord[0] * (p[:, 1] - p[0, 1]) - chord[1] * (p[:, 0] - p[0, 0])) / norm
        k = int(np.argmax(d))
        if d[k] > cfg.split_distance and 0 < k < len(p) - 1:
            stack.append((a + k + 1, b))
            stack.append((a, a + k + 1))
        else:
            out.append((a, b))
    return sorted(out)


def _weights(points: np.ndarray, origin: np.ndarray, normal: np.ndarray, cfg: ExtractConfig) -> np.ndarray:
    """Inverse perpendicular variance of each beam endpoint for a line with this normal."""
    v = points - origin
    r = np.maximum(np.hypot(v[:, 0], v[:, 1]), 1e-6)
    cos_phi = np.abs(v @ normal) / r
    var = cfg.range_sigma**2 * cos_phi**2 + (r * cfg.bearing_sigma) ** 2 * (1 - cos_phi**2)
    return 1.0 / np.maximum(var, 1e-10)


def _tls(points: np.ndarray, w: np.ndarray | None) -> tuple[float, float, np.ndarray]:
    """Weighted total least squares (``w`` None: unit weights): (rho, alpha, centroid), rho >= 0.
    Scalars go through ``math``: a scan fits thousands of short lines, numpy's per-call cost
    would dominate."""
    if w is None:
        m = points.mean(axis=0)
        d = points - m
        S = d.T @ d
    else:
        m = (w @ points) / w.sum()
        d = points - m
        S = (d.T * w) @ d
    alpha = 0.5 * math.atan2(-2.0 * float(S[0, 1]), float(S[1, 1] - S[0, 0]))
    rho = float(m[0]) * math.cos(alpha) + float(m[1]) * math.sin(alpha)
    if rho < 0:
        rho, alpha = -rho, alpha + math.pi
    return rho, (alpha + math.pi) % (2 * math.pi) - math.pi, m


def fit_segment(points: np.ndarray, origin: np.ndarray, first: int, cfg: ExtractConfig) -> Segment | None:
    """The weighted fit of one run of points, with its (rho, alpha) covariance; None if the
    points do not form one line (a residual beyond the split distance)."""
    rho, alpha, _ = _tls(points, None)
    w = _weights(points, origin, np.array([math.cos(alpha), math.sin(alpha)]), cfg)
    rho, alpha, m = _tls(points, w)
    c, sn = math.cos(alpha), math.sin(alpha)
    n = np.array([c, sn])
    t = np.array([-sn, c])
    res = points @ n - rho
    if float(np.max(np.abs(res))) > cfg.split_distance:
        return None
    s = (points - m) @ t
    # Pfister: at the weighted centroid, offset and angle are independent
    var_offset = 1.0 / float(w.sum())
    var_alpha = 1.0 / max(float(w @ (s * s)), 1e-12)
    # the model noise may be optimistic (texture, mixed pixels): scale by the observed fit
    dof = max(len(points) - 2, 1)
    scale = max(1.0, float(w @ (res * res)) / dof)
    # J = [[1, m.t], [0, 1]] moves the offset from the centroid to the foot: J diag J^T
    mt = float(m @ t)
    cov = scale * np.array([[var_offset + mt * mt * var_alpha, mt * var_alpha], [mt * var_alpha, var_alpha]])
    foot = rho * n
    s1, s2 = float(points[0] @ t), float(points[-1] @ t)
    return Segment(rho, alpha, cov, foot + s1 * t, foot + s2 * t, len(points), first, first + len(points))


def _gaps_ok(points: np.ndarray, seg: Segment, cfg: ExtractConfig) -> bool:
    t = np.array([-np.sin(seg.alpha), np.cos(seg.alpha)])
    s = np.sort(points @ t)
    return bool(len(s) < 2 or np.max(np.diff(s)) <= cfg.max_gap)


def _merge(points: np.ndarray, origin: np.ndarray, segs: list[Segment], cfg: ExtractConfig) -> list[Segment]:
    """Merge neighbours of one cluster whose lines agree and whose union is still one line."""
    out: list[Segment] = []
    for seg in segs:
        if out and out[-1].last == seg.first:
            prev = out[-1]
            dang = abs((prev.alpha - seg.alpha + np.pi) % (2 * np.pi) - np.pi)
            # neighbours that agree roughly are merged if their union is still one line
            if dang < cfg.merge_angle:
                merged = fit_segment(points[prev.first : seg.last], origin, prev.first, cfg)
                if merged is not None:
                    out[-1] = merged
                    continue
        out.append(seg)
    return out


def _intersection(a: Segment, b: Segment) -> tuple[np.ndarray, np.ndarray] | None:
    """Where two lines cross, with the covariance propagated from both fits."""
    A = np.array([[np.cos(a.alpha), np.sin(a.alpha)], [np.cos(b.alpha), np.sin(b.alpha)]])
    det = np.linalg.det(A)
    if abs(det) < 1e-6:
        return None
    Ai = np.linalg.inv(A)
    p = Ai @ np.array([a.rho, b.rho])
    # A p = rho  =>  dp = A^-1 (d rho - dA p), row i of dA/d alpha_i is (-sin, cos)
    J = np.zeros((2, 4))
    for i, seg in enumerate((a, b)):
        J[:, 2 * i] = Ai[:, i]
        J[:, 2 * i + 1] = -Ai[:, i] * (np.array([-np.sin(seg.alpha), np.cos(seg.alpha)]) @ p)
    C = np.zeros((4, 4))
    C[:2, :2], C[2:, 2:] = a.cov, b.cov
    return p, J @ C @ J.T


def lshapes(segments: list[Segment], cfg: ExtractConfig) -> list[LShape]:
    """Neighbouring segments whose near ends meet at a steep angle."""
    out: list[LShape] = []
    for i in range(len(segments) - 1):
        a, b = segments[i], segments[i + 1]
        if np.hypot(*(a.p2 - b.p1)) > cfg.corner_gap:
            continue
        dang = abs((a.alpha - b.alpha + np.pi) % (2 * np.pi) - np.pi)
        if not cfg.corner_min_angle <= dang <= np.pi - cfg.corner_min_angle:
            continue
        hit = _intersection(a, b)
        if hit is None:
            continue
        p, cov = hit
        if np.hypot(*(p - a.p2)) > cfg.corner_gap or np.hypot(*(p - b.p1)) > cfg.corner_gap:
            continue
        da, db = a.p1 - p, b.p2 - p
        la, lb = float(np.hypot(*da)), float(np.hypot(*db))
        if la < 1e-6 or lb < 1e-6:
            continue
        da, db = da / la, db / lb
        n_a = np.array([np.cos(a.alpha), np.sin(a.alpha)])
        out.append(LShape(p, cov, (i, i + 1), bool(n_a @ db > 0), np.stack([da, db]), (la, lb)))
    return out


def extract(points: np.ndarray, origin: np.ndarray, cfg: ExtractConfig) -> ScanFeatures:
    """Segments and L-shapes of one scan (points in the base frame, ``origin`` = the sensor)."""
    segs: list[Segment] = []
    for lo, hi in _clusters(points, origin, cfg):
        run: list[Segment] = []
        for a, b in _split(points, lo, hi, cfg):
            seg = fit_segment(points[a:b], origin, a, cfg)
            if seg is not None:
                run.append(seg)
        segs.extend(s for s in _merge(points, origin, run, cfg) if _gaps_ok(points[s.first : s.last], s, cfg))
    return ScanFeatures(points, segs, lshapes(segs, cfg))
