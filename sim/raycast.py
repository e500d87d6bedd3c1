"""Vectorised 2D ray casting: many scans x all beams against line segments and circles.

Brute force (every beam against every segment) costs beams x segments per scan. Instead each
segment is first turned into the range of beam indices it subtends from the sensor (angular
culling), so only (beam, segment) pairs that can intersect are tested, and in growing range
passes (3 m, 8 m, range_max), so a beam stopped by a near wall never tests the walls behind it. The beams of one scan are a uniform fan ``alpha0 + i * step``
(``step > 0``) relative to each scan's heading.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2 * np.pi
BATCH = 64  # scans per vectorised batch (bounds memory: pairs ~ BATCH x beams x depth)


def _spans(lo: np.ndarray, hi: np.ndarray, step: float, beams: int) -> tuple[np.ndarray, np.ndarray]:
    """First beam index and count of beams whose angle (``i * step`` in [0, 2pi)) lies in
    ``[lo, hi]``, widened by one beam each side (the exact test rejects the extras)."""
    i0 = np.clip(np.ceil(lo / step) - 1, 0, beams)
    i1 = np.clip(np.floor(hi / step) + 1, -1, beams - 1)
    return i0.astype(np.int64), np.maximum(i1 - i0 + 1, 0).astype(np.int64)


def _distances(origins: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Distance ``(K, S)`` from each origin to each segment."""
    p, e = segs[:, :2], segs[:, 2:] - segs[:, :2]
    w = origins[:, None, :] - p[None]  # (K, S, 2)
    u = np.clip((w * e[None]).sum(2) / np.maximum((e * e).sum(1), 1e-18), 0, 1)
    return np.hypot(*(w - u[..., None] * e[None]).transpose(2, 0, 1))


def _spans_of(
    origins: np.ndarray,
    yaws: np.ndarray,
    segs: np.ndarray,
    k: np.ndarray,
    s: np.ndarray,
    alpha0: float,
    step: float,
    beams: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Beam spans ``(k, s, first beam, count)`` subtended by segment s from scan k (two spans
    where it straddles the fan's 2pi seam)."""
    p, q, o = segs[s, :2], segs[s, 2:], origins[k]
    a1 = np.arctan2(p[:, 1] - o[:, 1], p[:, 0] - o[:, 0])
    a2 = np.arctan2(q[:, 1] - o[:, 1], q[:, 0] - o[:, 0])
    d = np.mod(a2 - a1 + np.pi, TWO_PI) - np.pi
    rel = np.mod(a1 - yaws[k] - alpha0, TWO_PI)
    lo = rel + np.minimum(d, 0.0)
    hi = rel + np.maximum(d, 0.0)
    wrap = lo < 0
    lo[wrap] += TWO_PI
    hi[wrap] += TWO_PI
    i0a, na = _spans(lo, hi, step, beams)
    i0b, nb = _spans(lo - TWO_PI, hi - TWO_PI, step, beams)
    return (
        np.concatenate([k, k]),
        np.concatenate([s, s]),
        np.concatenate([i0a, i0b]),
        np.concatenate([na, nb]),
    )


def _expand(i0: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Span index and beam index of every beam in the spans."""
    rep = np.repeat(np.arange(len(n)), n)
    return rep, i0[rep] + (np.arange(len(rep)) - np.repeat(np.cumsum(n) - n, n))


def _passes(rmax: float) -> list[float]:
    """Growing range limits: a pass only tests segments within its limit, for beams that found
    nothing closer, so distant walls are only tested by the few beams that reach them."""
    return [r for r in PASSES if r < rmax] + [rmax]


PASSES = (3.0, 8.0)


def cast_segments(
    origins: np.ndarray,
    yaws: np.ndarray,
    segs: np.ndarray,
    alpha0: float,
    step: float,
    beams: int,
    rmax: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ranges ``(K, beams)`` to the nearest segment (``inf`` where nothing within ``rmax``), the
    cosine of the incidence angle there (1 = head-on, 0 = grazing) and the segment hit (-1).

    Exact: a pass with limit r finds every hit nearer than r (such a hit lies on a segment
    within r), so a beam resolved in a pass needs no further pass."""
    K = len(origins)
    rng = np.full((K, beams), np.inf)
    cosinc = np.ones((K, beams))
    hit = np.full((K, beams), -1, dtype=np.int64)
    if not len(segs) or not K:
        return rng, cosinc, hit
    ca, sa = np.cos(alpha0 + step * np.arange(beams)), np.sin(alpha0 + step * np.arange(beams))
    for b0 in range(0, K, BATCH):
        o, y = origins[b0 : b0 + BATCH], yaws[b0 : b0 + BATCH]
        nk = len(o)
        dist = _distances(o, segs)
        k_all, s_all = np.nonzero(dist <= rmax)
        k_all, s_all, i0_all, n_all = _spans_of(o, y, segs, k_all, s_all, alpha0, step, beams)
        d_all = dist[k_all, s_all]
        best = np.full(nk * beams, np.inf)
        cos_b = np.ones(nk * beams)
        hit_b = np.full(nk * beams, -1, dtype=np.int64)
        open_ = np.ones((nk, beams), bool)
        for limit in _passes(rmax):
            # spans of segments within this pass's limit that still cover an unresolved beam
            cum = np.concatenate([np.zeros((nk, 1), np.int64), np.cumsum(open_, axis=1)], axis=1)
            k, i0, n = k_all, i0_all, n_all
            live = (d_all <= limit) & (n > 0)
            live &= cum[k, np.minimum(i0 + n, beams)] - cum[k, np.minimum(i0, beams)] > 0
            k, s, i0, n = k[live], s_all[live], i0[live], n[live]
            rep, b = _expand(i0, n)
            k, s = k[rep], s[rep]
            keep = open_[k, b]
            k, s, b = k[keep], s[keep], b[keep]
            cy, sy = np.cos(y[k]), np.sin(y[k])
            dx, dy = cy * ca[b] - sy * sa[b], sy * ca[b] + cy * sa[b]
            p, e = segs[s, :2], segs[s, 2:] - segs[s, :2]
            wx, wy = p[:, 0] - o[k, 0], p[:, 1] - o[k, 1]
            den = dx * e[:, 1] - dy * e[:, 0]
            ok = np.abs(den) > 1e-12
            den = np.where(ok, den, 1.0)
            t = (wx * e[:, 1] - wy * e[:, 0]) / den
            u = (wx * dy - wy * dx) / den
            ok &= (t > 1e-9) & (t <= limit) & (u >= -1e-9) & (u <= 1 + 1e-9)
            k, s, b, t = k[ok], s[ok], b[ok], t[ok]
            c = np.abs(den[ok]) / np.hypot(e[ok, 0], e[ok, 1])
            flat = k * beams + b
            np.minimum.at(best, flat, t)
            win = t == best[flat]
            cos_b[flat[win]] = c[win]
            hit_b[flat[win]] = s[win]
            open_ = ~np.isfinite(best).reshape(nk, beams)
            if not open_.any():
                break
        rng[b0 : b0 + BATCH] = best.reshape(nk, beams)
        cosinc[b0 : b0 + BATCH] = cos_b.reshape(nk, beams)
        hit[b0 : b0 + BATCH] = hit_b.reshape(nk, beams)
    return rng, cosinc, hit


def cast_circles(
    origins: np.ndarray,
    yaws: np.ndarray,
    centres: np.ndarray,
    radius: float,
    alpha0: float,
    step: float,
    beams: int,
) -> np.ndarray:
    """Ranges ``(K, beams)`` to the nearest of each scan's circles ``centres (K, C, 2)`` (legs)."""
    K = len(origins)
    out = np.full((K, beams), np.inf)
    if centres.size == 0:
        return out
    ang = alpha0 + step * np.arange(beams)
    for b0 in range(0, K, BATCH):
        o, y, c = origins[b0 : b0 + BATCH], yaws[b0 : b0 + BATCH], centres[b0 : b0 + BATCH]
        phi = y[:, None] + ang[None]  # (k, B)
        d = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # (k, B, 2)
        w = c - o[:, None]  # (k, C, 2)
        tc = np.einsum("kbi,kci->kbc", d, w)
        h2 = (w * w).sum(-1)[:, None, :] - tc**2
        hit = (h2 <= radius**2) & (tc > 0)
        t = np.where(hit, tc - np.sqrt(np.maximum(radius**2 - h2, 0)), np.inf)
        out[b0 : b0 + BATCH] = t.min(axis=2)
    return out
