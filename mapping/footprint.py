"""A column judged as one closed footprint, not per outline edge. A round column's outline has
edges of a few cm: one bin each, never enough for a verdict of its own, and the free cells just
outside an edge (beams grazing past) looked like beams crossing it. Here the bins run round the
whole outline, a hit counts on the side it came from (the outward normal at its nearest outline
point), the offset is one 2D translation, and *crossed* needs beams that went through the
footprint's interior (eroded by a cell, against alignment error) and ended beyond it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import shapely
from scipy.spatial import cKDTree

from bimloc.mapping.config import CompareConfig
from bimloc.mapping.grid import Beams
from bimloc.mapping.surfaces import SurfaceResult


class Outline(NamedTuple):
    """A footprint and its CCW outline's edges (storey frame, m): starts, unit directions,
    lengths and outward normals; built once per column by :func:`outline` and read by every
    fit of it."""

    poly: shapely.Geometry
    a: np.ndarray
    u: np.ndarray
    lengths: np.ndarray
    out: np.ndarray


def outline(poly: shapely.Geometry) -> Outline:
    """The footprint's outline edges (zero-length edges dropped)."""
    ring = shapely.get_coordinates(shapely.geometry.polygon.orient(poly, 1.0).exterior)
    d = np.diff(ring, axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    ok = lengths > 1e-9
    a, d, lengths = ring[:-1][ok], d[ok], lengths[ok]
    u = d / lengths[:, None]
    return Outline(poly, a, u, lengths, np.stack([u[:, 1], -u[:, 0]], 1))


def _nearest(
    q: np.ndarray, a: np.ndarray, u: np.ndarray, lengths: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point: arc-length position of its nearest outline point, that point, its edge."""
    t = np.clip(((q[:, None, :] - a[None]) * u[None]).sum(-1), 0.0, lengths[None])
    foot = a[None] + u[None] * t[..., None]
    k = np.argmin(np.hypot(*(q[:, None, :] - foot).transpose(2, 0, 1)), 1)
    r = np.arange(len(q))
    return np.concatenate([[0.0], np.cumsum(lengths)])[k] + t[r, k], foot[r, k], k


def _crossing(poly: shapely.Geometry, b: Beams, res: float) -> np.ndarray:
    """Points where beams that crossed the footprint's interior entered it (on its bounding
    circle): beams through the eroded footprint that ended outside the footprint."""
    inner = poly.buffer(-res)
    if inner.is_empty:
        inner = poly.centroid.buffer(res / 2)
    c = np.array(inner.centroid.coords[0])
    radius = float(np.hypot(*(shapely.get_coordinates(inner) - c).T).max())
    tc = ((c - b.origin) * b.direction).sum(1)
    perp = np.hypot(*(b.origin + b.direction * tc[:, None] - c).T)
    cand = np.flatnonzero((perp < radius) & (tc > 0) & (tc - radius < b.length) & b.returned)  # no return: no evidence
    if not len(cand):
        return np.zeros((0, 2))
    o, e = b.origin[cand], b.endpoints[cand]
    through = shapely.intersects(shapely.linestrings(np.stack([o, e], 1)), inner)
    through &= ~shapely.contains_xy(poly, e[:, 0], e[:, 1]) & ~shapely.contains_xy(poly, o[:, 0], o[:, 1])
    cand = cand[through]
    back = np.sqrt(np.maximum(radius**2 - perp[cand] ** 2, 0.0))
    return b.origin[cand] + b.direction[cand] * (tc[cand] - back)[:, None]


def _evidence(
    q: np.ndarray, qd: np.ndarray, o: Outline, v: np.ndarray, nb: int, cfg: CompareConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hit bins, per-bin median signed distance and per-bin outward normal of the returns that
    came from outside the footprint moved by ``v``; bins are placed round the moved outline."""
    a, u, lengths, out = o.a, o.u, o.lengths, o.out
    s, foot, k = _nearest(q, a + v, u, lengths)
    gap = np.hypot(*(q - foot).T)
    sign = np.where(shapely.contains_xy(o.poly, *(q - v).T), -1.0, 1.0)
    nrm = np.where(gap[:, None] > 1e-6, sign[:, None] * (q - foot) / np.maximum(gap, 1e-12)[:, None], out[k])
    near = (gap <= cfg.band) & ((qd * nrm).sum(1) < 0)  # came from the side it faces
    e, k = sign[near] * gap[near], k[near]
    bins = np.minimum((s[near] / lengths.sum() * nb).astype(int), nb - 1)
    count = np.bincount(bins, minlength=nb)
    groups = np.split(np.argsort(bins, kind="stable"), np.cumsum(count)[:-1])
    med = np.array([np.median(e[g]) for g in groups if len(g)])
    bn = np.array([out[k[g]].mean(0) for g in groups if len(g)]).reshape(-1, 2)
    return count > 0, med, bn / np.maximum(np.hypot(*bn.T), 1e-12)[:, None]


def _translation(
    q: np.ndarray, qd: np.ndarray, o: Outline, nb: int, cfg: CompareConfig
) -> tuple[np.ndarray, float]:
    """The 2D offset most bins agree with (a grid vote, the smallest offset on ties, so a side
    never seen is not moved), then refined against the moved outline (a large offset of a small
    round column is not linear in the first residuals); and the share of bins agreeing."""
    _, med, bn = _evidence(q, qd, o, np.zeros(2), nb, cfg)
    g = np.arange(-cfg.band, cfg.band + 1e-9, cfg.agree)
    shifts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    votes = (np.abs(med[None] - shifts @ bn.T) <= cfg.agree).sum(1)
    top = shifts[votes == votes.max()]
    v = top[np.argmin(np.hypot(*top.T))]
    for gate in (0.15, 0.08, cfg.agree, cfg.agree, cfg.agree):
        _, med, bn = _evidence(q, qd, o, v, nb, cfg)
        keep = np.abs(med) <= max(gate, cfg.agree)
        if keep.sum() < 2:
            break
        v = v + np.linalg.lstsq(bn[keep], med[keep], rcond=0.3)[0]
    _, med, _ = _evidence(q, qd, o, v, nb, cfg)
    return v, float((np.abs(med) <= cfg.agree).mean()) if len(med) else 0.0


def translation(o: Outline, q: np.ndarray, qd: np.ndarray, cfg: CompareConfig) -> np.ndarray:
    """The footprint's 2D translation (m) from the returns ``q`` that came along ``qd``, as
    :func:`judge_footprint` fits it: for one visit's returns alone."""
    return _translation(q, qd, o, max(int(o.lengths.sum() / cfg.step), 1), cfg)[0]


def judge_footprint(
    poly: shapely.Geometry,
    tree: cKDTree,
    pts: np.ndarray,
    dirs: np.ndarray,
    beams: Beams,
    res: float,
    cfg: CompareConfig,
) -> SurfaceResult:
    """One :class:`SurfaceResult` for the whole footprint; ``offset`` along ``normal`` is its
    translation (so the element's least-squares over ``normal`` gives the translation back)."""
    o = outline(poly)
    a, u, lengths = o.a, o.u, o.lengths
    per = float(lengths.sum())
    nb = max(int(per / cfg.step), 1)
    c = np.array(poly.centroid.coords[0])
    radius = float(np.hypot(*(a - c).T).max())
    idx = tree.query_ball_point(c, r=radius + cfg.band) if len(pts) else []
    q = pts[idx] if len(idx) else np.zeros((0, 2))
    qd = dirs[idx] if len(idx) else np.zeros((0, 2))
    hit, _, _ = _evidence(q, qd, o, np.zeros(2), nb, cfg)
    entry = _crossing(poly, beams, res)
    cbins = np.minimum((_nearest(entry, a, u, lengths)[0] / per * nb).astype(int), nb - 1)
    crossed = (np.bincount(cbins, minlength=nb) >= cfg.min_passes) & ~hit
    observed = hit | crossed
    r = SurfaceResult(
        "unobserved", normal=np.zeros(2), coverage=float(observed.mean()), hit_bins=int(hit.sum())
    )
    r.crossed_share = float(crossed.sum() / max(observed.sum(), 1))
    if r.coverage < cfg.min_coverage:
        return r
    if r.crossed_share >= cfg.pass_ratio:
        r.status = "absent"
        return r
    if r.hit_bins < max(3, 0.2 * nb):
        return r
    v, r.agreement = _translation(q, qd, o, nb, cfg)
    if r.agreement < cfg.min_agree:
        return r
    size = float(np.hypot(*v))
    r.offset, r.normal = size, (v / size if size > 1e-12 else np.zeros(2))
    r.status = "displaced" if size > cfg.tolerance else "confirmed"
    return r
