"""Vectorised 2D ray casting against line segments (and circles): the one geometric primitive
behind the simulator's scans and the localizer's visibility prediction.

Every array is in one 2D frame (both callers use the storey frame), lengths in metres, angles
in radians counter-clockwise. A segment ``k`` runs from ``a[k]`` to ``b[k]``; a ray from an
origin along a unit direction hits it at ray parameter ``t`` (the range, m) and segment
parameter ``u`` (0 at ``a``, 1 at ``b``). :func:`_intersect` is the one exact test; it accepts
``u`` a hair beyond the ends, so a ray through the shared end of two segments (a corner) does
not slip through between them by rounding.

Two fast paths give the brute-force answer (:func:`first_hits_brute`, every ray against every
segment, kept as the oracle for tests and benchmarks) while testing far fewer pairs:

- :func:`first_hits`: one origin, any ray directions (the localizer's visibility fan). Each
  segment is turned into the run of rays its angular interval covers (a sort of the ray angles
  and a binary search per segment end), widened by a ray each side, and only those pairs are
  tested.
- :func:`cast_segments`: many origins, each with a uniform fan ``alpha0 + i * step`` about its
  heading (the simulator's scans, batched). The run of beams a segment covers is index
  arithmetic, and the pairs are tested in growing range passes, so a beam stopped by a near
  wall never tests the walls behind it.

Glass, people, dropouts and noise are the simulator's policy on top (``bimloc.sim.sensor``).
"""

from __future__ import annotations

import numpy as np
import shapely

TWO_PI = 2 * np.pi
EPS = 1e-9  # m on the ray, and fraction of the segment beyond each end, still counted as a hit
PARALLEL = 1e-12  # |ray x segment| below which they count as parallel (no hit)
BATCH = 64  # scans per vectorised batch of cast_segments (pairs ~ BATCH x beams x depth)
PASSES = (3.0, 8.0)  # m, the range limits of cast_segments's passes before the last (range_max)


def _intersect(
    wx: np.ndarray, wy: np.ndarray, ex: np.ndarray, ey: np.ndarray, dx: np.ndarray, dy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact ray / segment test, elementwise (arrays broadcast).

    Parameters
    ----------
    wx, wy : segment start ``a`` minus the ray's origin (m).
    ex, ey : segment direction ``b - a`` (m).
    dx, dy : the ray's unit direction.

    Returns
    -------
    t : range along the ray to the hit (m), ``inf`` where the ray misses.
    u : where along the segment (0 at ``a``, 1 at ``b``); meaningful only where ``t`` is finite.
    den : the cross product ``d x e`` (m); ``|den| / |e|`` is the cosine of the incidence angle.
    """
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / den
        u = (wx * dy - wy * dx) / den
    ok = (np.abs(den) > PARALLEL) & (t > EPS) & (u >= -EPS) & (u <= 1 + EPS)
    return np.where(ok, t, np.inf), u, den


def distances(origins: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance ``(K, S)`` (m) from each origin ``(K, 2)`` to each segment ``a[s] -> b[s]``
    (``(S, 2)`` each): a ray within range ``r`` can only hit a segment within ``r``."""
    e = b - a
    w = origins[:, None, :] - a[None]  # (K, S, 2)
    u = np.clip((w * e[None]).sum(2) / np.maximum((e * e).sum(1), 1e-18), 0, 1)
    return np.hypot(*(w - u[..., None] * e[None]).transpose(2, 0, 1))


def first_hits_brute(
    origin: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray, max_range: float = np.inf
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`first_hits` by testing every ray against every segment (``(m, k)`` arrays)."""
    m = len(directions)
    if len(a) == 0:
        return np.full(m, np.inf), np.full(m, -1), np.zeros(m)
    e, w = b - a, a - origin
    t, u, _ = _intersect(w[:, 0], w[:, 1], e[:, 0], e[:, 1], directions[:, 0:1], directions[:, 1:2])
    k = np.argmin(t, axis=1)
    rows = np.arange(m)
    dist = t[rows, k]
    dist[dist > max_range] = np.inf
    hit = np.isfinite(dist)
    return dist, np.where(hit, k, -1), np.where(hit, np.clip(u[rows, k], 0.0, 1.0), 0.0)


def _runs(sorted_angles: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and length, in the sorted ray order, of the rays whose angle lies in [lo, hi]
    (lo in [-pi, pi)), widened by one ray at each end; a run past +pi wraps to the start."""
    m = len(sorted_angles)
    i0 = np.maximum(np.searchsorted(sorted_angles, lo, "left") - 1, 0)
    i1 = np.minimum(np.searchsorted(sorted_angles, hi, "right") + 1, m)
    # the part beyond +pi continues at -pi
    j1 = np.where(hi > np.pi, np.minimum(np.searchsorted(sorted_angles, hi - TWO_PI, "right") + 1, m), 0)
    return np.concatenate([i0, np.zeros_like(j1)]), np.concatenate([i1 - i0, j1])


def _expand(i0: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Run index and position of every element of the runs ``i0[j] .. i0[j] + n[j] - 1``."""
    rep = np.repeat(np.arange(len(n)), n)
    return rep, i0[rep] + (np.arange(len(rep)) - np.repeat(np.cumsum(n) - n, n))


def first_hits(
    origin: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray, max_range: float = np.inf
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first segment each ray hits, testing only the rays within each segment's angular
    interval (module docstring); equal to :func:`first_hits_brute`.

    Parameters
    ----------
    origin : (2,) the rays' common origin (m).
    directions : (m, 2) unit ray directions, in any order.
    a, b : (k, 2) segment ends (m).
    max_range : hits beyond it (m) count as misses; segments farther than it are dropped first.

    Returns
    -------
    dist : (m,) range to the hit (m), ``inf`` where none.
    seg : (m,) index of the segment hit (-1 if none; the lowest among equally near ones).
    along : (m,) where along that segment the hit lies (0 at ``a``, 1 at ``b``; 0 if none).
    """
    m = len(directions)
    dist, seg, along = np.full(m, np.inf), np.full(m, -1), np.zeros(m)
    if np.isfinite(max_range) and len(a):
        keep = np.flatnonzero(distances(origin[None], a, b)[0] <= max_range)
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
    pair, pos = _expand(start, np.maximum(count, 0))
    pair_seg, pair_ray = np.tile(np.arange(len(a)), 2)[pair], order[pos]
    t, u, _ = _intersect(
        w[:, 0][pair_seg], w[:, 1][pair_seg], e[:, 0][pair_seg], e[:, 1][pair_seg],
        directions[:, 0][pair_ray], directions[:, 1][pair_ray],
    )  # fmt: skip
    hit = np.flatnonzero(np.isfinite(t))
    if not len(hit):
        return dist, seg, along
    pair_ray, pair_seg, t, u = pair_ray[hit], pair_seg[hit], t[hit], u[hit]
    # per ray: the nearest hit, the lowest segment index among equally near ones (a stable
    # sort of the pairs by ray, then minima per ray instead of a three-key sort)
    by_ray = np.argsort(pair_ray.astype(np.int16) if m < 2**15 else pair_ray, kind="stable")
    pair_ray, pair_seg, t, u = pair_ray[by_ray], pair_seg[by_ray], t[by_ray], u[by_ray]
    first = np.flatnonzero(np.r_[True, pair_ray[1:] != pair_ray[:-1]])
    group = np.cumsum(np.r_[False, pair_ray[1:] != pair_ray[:-1]])
    nearest = np.minimum.reduceat(t, first)
    tied = t == nearest[group]
    lowest = np.minimum.reduceat(np.where(tied, pair_seg, len(a)), first)
    pick = np.flatnonzero(tied & (pair_seg == lowest[group]))
    pick = pick[np.r_[True, group[pick[1:]] != group[pick[:-1]]]]  # one per ray (runs may overlap)
    r = pair_ray[pick]
    dist[r], seg[r], along[r] = t[pick], pair_seg[pick], np.clip(u[pick], 0.0, 1.0)
    return dist, seg, along


def ray_hits(origin: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Range (m) along each ray (unit ``directions``, (m, 2)) from ``origin`` to the nearest of
    the segments ``a[k] -> b[k]``; ``inf`` where a ray hits nothing."""
    return first_hits(origin, directions, a, b)[0]


def _fan_spans(lo: np.ndarray, hi: np.ndarray, step: float, beams: int) -> tuple[np.ndarray, np.ndarray]:
    """First beam index and count of beams whose angle (``i * step`` in [0, 2pi)) lies in
    ``[lo, hi]``, widened by one beam each side (the exact test rejects the extras)."""
    i0 = np.clip(np.ceil(lo / step) - 1, 0, beams)
    i1 = np.clip(np.floor(hi / step) + 1, -1, beams - 1)
    return i0.astype(np.int64), np.maximum(i1 - i0 + 1, 0).astype(np.int64)


def _spans_of(
    origins: np.ndarray,
    yaws: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    k: np.ndarray,
    s: np.ndarray,
    alpha0: float,
    step: float,
    beams: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Beam spans ``(k, s, first beam, count)`` subtended by segment s from scan k (two spans
    where it straddles the fan's 2pi seam)."""
    p, q, o = a[s], b[s], origins[k]
    a1 = np.arctan2(p[:, 1] - o[:, 1], p[:, 0] - o[:, 0])
    a2 = np.arctan2(q[:, 1] - o[:, 1], q[:, 0] - o[:, 0])
    d = np.mod(a2 - a1 + np.pi, TWO_PI) - np.pi
    rel = np.mod(a1 - yaws[k] - alpha0, TWO_PI)
    lo = rel + np.minimum(d, 0.0)
    hi = rel + np.maximum(d, 0.0)
    wrap = lo < 0
    lo[wrap] += TWO_PI
    hi[wrap] += TWO_PI
    i0a, na = _fan_spans(lo, hi, step, beams)
    i0b, nb = _fan_spans(lo - TWO_PI, hi - TWO_PI, step, beams)
    return (
        np.concatenate([k, k]),
        np.concatenate([s, s]),
        np.concatenate([i0a, i0b]),
        np.concatenate([na, nb]),
    )


def _passes(rmax: float) -> list[float]:
    """Growing range limits: a pass only tests segments within its limit, for beams that found
    nothing closer, so distant walls are only tested by the few beams that reach them."""
    return [r for r in PASSES if r < rmax] + [rmax]


def cast_segments(
    origins: np.ndarray,
    yaws: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    alpha0: float,
    step: float,
    beams: int,
    rmax: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cast a uniform beam fan from each of many origins (module docstring); per scan equal to
    :func:`first_hits_brute` with the fan's directions, up to the index among equally near hits.

    Parameters
    ----------
    origins : (K, 2) the scans' origins (m).
    yaws : (K,) the heading each fan is measured from (rad).
    a, b : (S, 2) segment ends (m).
    alpha0, step : beam ``i`` points at ``yaw + alpha0 + i * step`` (rad; ``step > 0``).
    beams : beams per fan.
    rmax : range limit (m).

    Returns
    -------
    ranges : (K, beams) range to the nearest segment (m), ``inf`` where none within ``rmax``.
    cosinc : (K, beams) cosine of the incidence angle there (1 = head-on, 0 = grazing; 1 if none).
    hit : (K, beams) index of the segment hit (-1 if none).

    Exact: a pass with limit r finds every hit nearer than r (such a hit lies on a segment
    within r), so a beam resolved in a pass needs no further pass.
    """
    n_scans = len(origins)
    rng = np.full((n_scans, beams), np.inf)
    cosinc = np.ones((n_scans, beams))
    hit = np.full((n_scans, beams), -1, dtype=np.int64)
    if not len(a) or not n_scans:
        return rng, cosinc, hit
    ca, sa = np.cos(alpha0 + step * np.arange(beams)), np.sin(alpha0 + step * np.arange(beams))
    e_all = b - a
    for b0 in range(0, n_scans, BATCH):
        o, y = origins[b0 : b0 + BATCH], yaws[b0 : b0 + BATCH]
        nk = len(o)
        dist = distances(o, a, b)
        k_all, s_all = np.nonzero(dist <= rmax)
        k_all, s_all, i0_all, n_all = _spans_of(o, y, a, b, k_all, s_all, alpha0, step, beams)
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
            rep, beam = _expand(i0, n)
            k, s = k[rep], s[rep]
            keep = open_[k, beam]
            k, s, beam = k[keep], s[keep], beam[keep]
            cy, sy = np.cos(y[k]), np.sin(y[k])
            dx, dy = cy * ca[beam] - sy * sa[beam], sy * ca[beam] + cy * sa[beam]
            e = e_all[s]
            t, _, den = _intersect(a[s, 0] - o[k, 0], a[s, 1] - o[k, 1], e[:, 0], e[:, 1], dx, dy)
            ok = t <= limit
            k, s, beam, t = k[ok], s[ok], beam[ok], t[ok]
            c = np.abs(den[ok]) / np.hypot(e[ok, 0], e[ok, 1])
            flat = k * beams + beam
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
    """Ranges ``(K, beams)`` (m; ``inf`` where none) from each origin ``(K, 2)`` along its fan
    (as in :func:`cast_segments`) to the nearest of its own circles ``centres (K, C, 2)`` of
    ``radius`` (m): the simulator's people's legs."""
    n_scans = len(origins)
    out = np.full((n_scans, beams), np.inf)
    if centres.size == 0:
        return out
    ang = alpha0 + step * np.arange(beams)
    for b0 in range(0, n_scans, BATCH):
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


def geometry_segments(geom: shapely.Geometry) -> np.ndarray:
    """Consecutive vertex pairs of every line or ring in ``geom`` as ``(n, 4)`` (a polygon by its
    boundary), the segments the casts here take."""
    if isinstance(geom, shapely.Polygon):
        geom = geom.boundary
    parts = shapely.get_parts(geom)
    out = []
    for part in parts:
        c = shapely.get_coordinates(part)
        if len(c) >= 2:
            out.append(np.hstack([c[:-1], c[1:]]))
    return np.vstack(out) if out else np.zeros((0, 4))
