"""Vectorised 2D ray casting: many scans x all beams against line segments and circles.

Brute force (every beam against every segment) costs beams x segments per scan. Instead each
segment is first turned into the range of beam indices it subtends from the sensor (angular
culling), so only (beam, segment) pairs that can intersect are tested: about beams x the number
of surfaces a beam crosses. The beams of one scan are a uniform fan ``alpha0 + i * step``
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


def _pairs(
    origins: np.ndarray,
    yaws: np.ndarray,
    segs: np.ndarray,
    alpha0: float,
    step: float,
    beams: int,
    rmax: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate (scan, segment, beam) triples for one batch."""
    p, q = segs[:, :2], segs[:, 2:]
    # distance culling: segments entirely beyond range
    e = q - p
    w = origins[:, None, :] - p[None]  # (K, S, 2)
    L2 = np.maximum((e * e).sum(1), 1e-18)
    u = np.clip((w * e[None]).sum(2) / L2, 0, 1)
    near = np.hypot(*(w - u[..., None] * e[None]).transpose(2, 0, 1)) <= rmax
    k, s = np.nonzero(near)
    o = origins[k]
    a1 = np.arctan2(p[s, 1] - o[:, 1], p[s, 0] - o[:, 0])
    a2 = np.arctan2(q[s, 1] - o[:, 1], q[s, 0] - o[:, 0])
    d = np.angle(np.exp(1j * (a2 - a1)))
    rel = np.mod(a1 - yaws[k] - alpha0, TWO_PI)
    lo = rel + np.minimum(d, 0.0)
    hi = rel + np.maximum(d, 0.0)
    wrap = lo < 0
    lo[wrap] += TWO_PI
    hi[wrap] += TWO_PI
    i0a, na = _spans(lo, hi, step, beams)
    i0b, nb = _spans(lo - TWO_PI, hi - TWO_PI, step, beams)
    nb[hi <= TWO_PI - step] = 0  # only spans crossing the 2pi seam continue from index 0
    i0 = np.concatenate([i0a, i0b])
    n = np.concatenate([na, nb])
    kk = np.concatenate([k, k])
    ss = np.concatenate([s, s])
    rep = np.repeat(np.arange(len(n)), n)
    beam = i0[rep] + (np.arange(len(rep)) - np.repeat(np.cumsum(n) - n, n))
    return kk[rep], ss[rep], beam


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
    cosine of the incidence angle there (1 = head-on, 0 = grazing) and the segment hit (-1)."""
    K = len(origins)
    rng = np.full((K, beams), np.inf)
    cosinc = np.ones((K, beams))
    hit = np.full((K, beams), -1, dtype=np.int64)
    if not len(segs) or not K:
        return rng, cosinc, hit
    ca, sa = np.cos(alpha0 + step * np.arange(beams)), np.sin(alpha0 + step * np.arange(beams))
    for b0 in range(0, K, BATCH):
        o, y = origins[b0 : b0 + BATCH], yaws[b0 : b0 + BATCH]
        k, s, b = _pairs(o, y, segs, alpha0, step, beams, rmax)
        cy, sy = np.cos(y[k]), np.sin(y[k])
        dx, dy = cy * ca[b] - sy * sa[b], sy * ca[b] + cy * sa[b]
        p, e = segs[s, :2], segs[s, 2:] - segs[s, :2]
        wx, wy = p[:, 0] - o[k, 0], p[:, 1] - o[k, 1]
        den = dx * e[:, 1] - dy * e[:, 0]
        ok = np.abs(den) > 1e-12
        den = np.where(ok, den, 1.0)
        t = (wx * e[:, 1] - wy * e[:, 0]) / den
        u = (wx * dy - wy * dx) / den
        ok &= (t > 1e-9) & (t <= rmax) & (u >= -1e-9) & (u <= 1 + 1e-9)
        k, s, b, t = k[ok], s[ok], b[ok], t[ok]
        c = np.abs(den[ok]) / np.hypot(e[ok, 0], e[ok, 1])
        flat = k * beams + b
        best = np.full(len(o) * beams, np.inf)
        np.minimum.at(best, flat, t)
        win = t == best[flat]
        cos_b = np.ones(len(o) * beams)
        cos_b[flat[win]] = c[win]
        hit_b = np.full(len(o) * beams, -1, dtype=np.int64)
        hit_b[flat[win]] = s[win]
        hit[b0 : b0 + BATCH] = hit_b.reshape(len(o), beams)
        rng[b0 : b0 + BATCH] = best.reshape(len(o), beams)
        cosinc[b0 : b0 + BATCH] = cos_b.reshape(len(o), beams)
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
