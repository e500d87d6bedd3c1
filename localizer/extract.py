"""Scan -> line segments and L-shapes, by split-and-merge with weighted least squares.

Follows Pfister et al. (ICRA 2003): each beam's perpendicular variance depends on its range
noise, its bearing jitter and the incidence angle, and the line (rho, alpha) is the weighted
total-least-squares fit, with a covariance that goes straight into the factor's noise model.
Everything is in the robot's base frame: lines are ``x cos(alpha) + y sin(alpha) = rho`` with
``rho >= 0`` (the normal points from the robot to the line).

Corners and column faces come from L-shapes: two neighbouring segments that meet steeply.
"""

from __future__ import annotations

import dataclasses
import itertools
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
    """Two segments meeting at a corner (base frame, metres): where, how sure, and which way the
    legs run; a convex one points at the sensor."""

    point: np.ndarray  # intersection of the two legs (base frame)
    cov: np.ndarray  # 2x2 covariance of the point
    legs: tuple[int, int]  # indices into the segment list
    convex: bool  # the corner points towards the sensor (an outside corner, a column's edge)
    directions: np.ndarray  # (2, 2): unit vectors from the corner along each leg
    lengths: tuple[float, float]


@dataclass(frozen=True, slots=True)
class ScanFeatures:
    """What one scan gives the association: its valid points and the segments and L-shapes
    extracted from them (base frame, metres)."""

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


def _split(
    points: np.ndarray, clusters: list[tuple[int, int]], cfg: ExtractConfig
) -> list[list[tuple[int, int]]]:
    """Iterative end-point fit: split each run where a point is farthest from its chord, until
    no point lies farther than ``split_distance``; the [start, stop) runs of each cluster, in
    order. The runs of one depth are worked at once, with the same arithmetic per point as one
    run at a time."""
    done: list[tuple[int, int]] = []
    todo = [(a, b) for a, b in clusters if b - a >= cfg.min_points]
    while todo:
        lo, hi = np.array(todo).T
        n = hi - lo
        starts = np.concatenate([[0], np.cumsum(n)[:-1]])
        owner = np.repeat(np.arange(len(todo)), n)
        at = np.arange(len(owner)) - starts[owner]  # position within its run
        p = points[lo[owner] + at]
        first, chord = points[lo], points[hi - 1] - points[lo]
        norm = np.hypot(chord[:, 0], chord[:, 1])
        c0, c1, f0, f1 = chord[owner, 0], chord[owner, 1], first[owner, 0], first[owner, 1]
        with np.errstate(divide="ignore", invalid="ignore"):  # a closed chord: dropped below
            d = np.abs(c0 * (p[:, 1] - f1) - c1 * (p[:, 0] - f0)) / norm[owner]
        worst = np.maximum.reduceat(d, starts)
        k = np.minimum.reduceat(np.where(d == worst[owner], at, len(points)), starts)  # first maximum
        split = (worst > cfg.split_distance) & (k > 0) & (k < n - 1)
        todo = []
        for a, b, j, cut, ok in zip(
            lo.tolist(), hi.tolist(), k.tolist(), split.tolist(), (norm >= 1e-9).tolist(), strict=True
        ):
            if not ok:
                continue
            if cut:
                todo.extend(r for r in ((a, a + j + 1), (a + j + 1, b)) if r[1] - r[0] >= cfg.min_points)
            else:
                done.append((a, b))
    done.sort()
    out: list[list[tuple[int, int]]] = [[] for _ in clusters]
    c = 0
    for run in done:
        while run[0] >= clusters[c][1]:
            c += 1
        out[c].append(run)
    return out


def fit_segment(points: np.ndarray, origin: np.ndarray, first: int, cfg: ExtractConfig) -> Segment | None:
    """The weighted fit of one run of points (the first is the scan's point ``first``), with
    its (rho, alpha) covariance; None if the points do not form one line (a residual beyond
    the split distance)."""
    seg = fit_segments(points, origin, [(0, len(points))], cfg)[0]
    return None if seg is None else dataclasses.replace(seg, first=first, last=first + len(points))


def _weighted_tls(P: np.ndarray, w: np.ndarray, starts: np.ndarray, n: np.ndarray):
    """Weighted total least squares of many runs at once, the runs being consecutive blocks of
    ``P`` (start indices ``starts``, lengths ``n``): (rho >= 0, alpha, centroid, total weight)
    arrays, one entry per run."""
    W = np.add.reduceat(w, starts)
    m = np.add.reduceat(w[:, None] * P, starts) / W[:, None]
    d = P - np.repeat(m, n, axis=0)
    sxx = np.add.reduceat(w * d[:, 0] * d[:, 0], starts)
    syy = np.add.reduceat(w * d[:, 1] * d[:, 1], starts)
    sxy = np.add.reduceat(w * d[:, 0] * d[:, 1], starts)
    alpha = 0.5 * np.arctan2(-2.0 * sxy, syy - sxx)
    rho = m[:, 0] * np.cos(alpha) + m[:, 1] * np.sin(alpha)
    neg = rho < 0
    rho, alpha = np.where(neg, -rho, rho), np.where(neg, alpha + np.pi, alpha)
    return rho, (alpha + np.pi) % (2 * np.pi) - np.pi, m, W


def fit_segments(
    points: np.ndarray, origin: np.ndarray, runs: list[tuple[int, int]], cfg: ExtractConfig
) -> list[Segment | None]:
    """The weighted line fit (Pfister) of each run ``[a, b)`` of ``points``, vectorised over the
    runs: a scan has a few dozen, and one numpy pass over all of them costs what one fit costs.
    Each beam's weight is its inverse variance perpendicular to the unweighted fit's line."""
    if not runs:
        return []
    n = np.array([b - a for a, b in runs])
    starts = np.concatenate([[0], np.cumsum(n)[:-1]])
    P = np.concatenate([points[a:b] for a, b in runs])
    _, alpha0, _, _ = _weighted_tls(P, np.ones(len(P)), starts, n)
    v = P - origin
    r = np.maximum(np.hypot(v[:, 0], v[:, 1]), 1e-6)
    a0 = np.repeat(alpha0, n)
    cos_phi = np.abs(v[:, 0] * np.cos(a0) + v[:, 1] * np.sin(a0)) / r
    var = cfg.range_sigma**2 * cos_phi**2 + (r * cfg.bearing_sigma) ** 2 * (1 - cos_phi**2)
    w = 1.0 / np.maximum(var, 1e-10)
    rho, alpha, m, W = _weighted_tls(P, w, starts, n)
    nx, ny = np.cos(alpha), np.sin(alpha)
    res = P[:, 0] * np.repeat(nx, n) + P[:, 1] * np.repeat(ny, n) - np.repeat(rho, n)
    worst = np.maximum.reduceat(np.abs(res), starts)
    d = P - np.repeat(m, n, axis=0)
    s = -d[:, 0] * np.repeat(ny, n) + d[:, 1] * np.repeat(nx, n)
    var_offset = 1.0 / W
    var_alpha = 1.0 / np.maximum(np.add.reduceat(w * s * s, starts), 1e-12)
    scale = np.maximum(1.0, np.add.reduceat(w * res * res, starts) / np.maximum(n - 2, 1))
    # Pfister: at the weighted centroid, offset and angle are independent; the model noise may
    # be optimistic (texture, mixed pixels), so it is scaled by the observed fit; J = [[1, m.t],
    # [0, 1]] moves the offset from the centroid to the foot of the normal: cov = J diag J^T
    mt = -m[:, 0] * ny + m[:, 1] * nx
    va, k, sc = var_alpha, mt, scale
    cov = np.empty((len(runs), 2, 2))
    cov[:, 0, 0], cov[:, 0, 1] = sc * (var_offset + k * k * va), sc * (k * va)
    cov[:, 1, 0], cov[:, 1, 1] = sc * (k * va), sc * va
    nv, tv = np.stack([nx, ny], axis=1), np.stack([-ny, nx], axis=1)
    foot = rho[:, None] * nv
    a_, b_ = np.array(runs).T
    # each end's position along the line: 2-vector dot products, as stacked matmuls (which
    # round as the single ones do)
    s1 = np.matmul(points[a_][:, None, :], tv[:, :, None])[:, 0]
    s2 = np.matmul(points[b_ - 1][:, None, :], tv[:, :, None])[:, 0]
    p1, p2 = foot + s1 * tv, foot + s2 * tv
    out: list[Segment | None] = []
    for i, ((a, b), bad, r, al) in enumerate(
        zip(runs, (worst > cfg.split_distance).tolist(), rho.tolist(), alpha.tolist(), strict=True)
    ):
        out.append(None if bad else Segment(r, al, cov[i], p1[i], p2[i], b - a, a, b))
    return out


def _gaps_ok(points: np.ndarray, segs: list[Segment], cfg: ExtractConfig) -> list[bool]:
    """Per segment: no gap along it between consecutive points wider than ``max_gap``."""
    if not segs:
        return []
    alpha = np.array([seg.alpha for seg in segs])
    t = np.stack([-np.sin(alpha), np.cos(alpha)], axis=1)
    proj = [points[seg.first : seg.last] @ t[i] for i, seg in enumerate(segs)]
    n = np.array([len(p) for p in proj])
    owner = np.repeat(np.arange(len(segs)), n)
    s = np.concatenate(proj)[np.lexsort((np.concatenate(proj), owner))]
    gap = np.where(owner[1:] == owner[:-1], np.diff(s), -np.inf)  # within one segment only
    widest = np.full(len(segs), -np.inf)
    np.maximum.at(widest, owner[1:], gap)
    return ((n < 2) | (widest <= cfg.max_gap)).tolist()


def _agree(prev: Segment, seg: Segment, cfg: ExtractConfig) -> bool:
    """Neighbours whose lines agree roughly (worth trying as one line)."""
    return (
        prev.last == seg.first
        and abs((prev.alpha - seg.alpha + np.pi) % (2 * np.pi) - np.pi) < cfg.merge_angle
    )


def _merge(
    points: np.ndarray,
    origin: np.ndarray,
    segs: list[Segment],
    cfg: ExtractConfig,
    fitted: dict[tuple[int, int], Segment | None] | None = None,
) -> list[Segment]:
    """Merge neighbours of one cluster whose lines agree and whose union is still one line
    (``fitted``: fits of runs already made, by [start, stop))."""
    fitted = fitted or {}
    out: list[Segment] = []
    for seg in segs:
        if out and _agree(out[-1], seg, cfg):
            prev = out[-1]
            run = (prev.first, seg.last)
            merged = (
                fitted[run] if run in fitted else fit_segment(points[run[0] : run[1]], origin, run[0], cfg)
            )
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
    if len(segments) < 2:
        return out
    gap = np.array([a.p2 for a in segments[:-1]]) - np.array([b.p1 for b in segments[1:]])
    apart = (np.hypot(gap[:, 0], gap[:, 1]) > cfg.corner_gap).tolist()
    for i in range(len(segments) - 1):
        a, b = segments[i], segments[i + 1]
        if apart[i]:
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
    per_cluster = _split(points, _clusters(points, origin, cfg), cfg)
    fits = iter(fit_segments(points, origin, [r for runs in per_cluster for r in runs], cfg))
    fitted = [[seg for seg in (next(fits) for _ in runs) if seg is not None] for runs in per_cluster]
    # the first merge each pair of neighbours would try, all fitted at once
    pairs = [(a.first, b.last) for segs in fitted for a, b in itertools.pairwise(segs) if _agree(a, b, cfg)]
    unions = dict(zip(pairs, fit_segments(points, origin, pairs, cfg), strict=True))
    merged: list[Segment] = []
    for segs in fitted:
        merged.extend(_merge(points, origin, segs, cfg, unions))
    segs = [seg for seg, ok in zip(merged, _gaps_ok(points, merged, cfg), strict=True) if ok]
    return ScanFeatures(points, segs, lshapes(segs, cfg))
