"""A line map from the occupancy grid: sequential RANSAC over the static cells, each line cut
into segments where its inliers leave a gap. Rows are ``x0 y0 x1 y1`` in the grid's frame."""

from __future__ import annotations

import numpy as np

from bimloc.mapping.grid import OccupancyGrid


def _runs(t: np.ndarray, gap: float) -> list[np.ndarray]:
    order = np.argsort(t)
    cut = np.flatnonzero(np.diff(t[order]) > gap) + 1
    return np.split(order, cut)


def line_map(
    grid: OccupancyGrid,
    tolerance: float = 0.04,
    min_length: float = 0.4,
    gap: float = 0.3,
    hypotheses: int = 300,
    seed: int = 0,
    max_lines: int = 500,
) -> np.ndarray:
    """Line segments (S, 4: x0, y0, x1, y1 in the grid's frame) through the grid's static cells, by
    repeated RANSAC: each round keeps the best-supported line's runs of at least ``min_length``
    (m) with gaps under ``gap`` (m), and removes their cells."""
    pts = grid.centres(grid.static())
    rng = np.random.default_rng(seed)
    min_pts = max(int(min_length / grid.resolution * 0.6), 3)
    out: list[np.ndarray] = []
    for _ in range(max_lines):
        if len(pts) < min_pts:
            break
        i = rng.integers(0, len(pts), hypotheses)
        # second point from the neighbourhood of the first: lines through nearby cells are walls
        j = rng.integers(0, len(pts), hypotheses * 8)
        d = pts[j].reshape(hypotheses, 8, 2) - pts[i][:, None, :]
        r = np.hypot(d[..., 0], d[..., 1])
        pick = np.argmin(np.where((r > 0.2) & (r < 2.0), r, np.inf), axis=1)
        u = d[np.arange(hypotheses), pick]
        ok = np.isfinite(r[np.arange(hypotheses), pick]) & (np.hypot(u[:, 0], u[:, 1]) > 0)
        if not ok.any():
            break
        u = u[ok] / np.hypot(u[ok, 0], u[ok, 1])[:, None]
        n = np.stack([-u[:, 1], u[:, 0]], 1)
        o = pts[i[ok]]
        dist = np.abs(np.einsum("hnk,hk->hn", pts[None] - o[:, None], n))
        support = (dist <= tolerance).sum(1)
        b = int(np.argmax(support))
        if support[b] < min_pts:
            break
        inl = np.flatnonzero(dist[b] <= tolerance)
        q = pts[inl]
        c = q.mean(0)
        _, v = np.linalg.eigh(np.cov((q - c).T))
        t_dir = v[:, 1]
        t = (q - c) @ t_dir
        used = np.zeros(len(pts), bool)
        for run in _runs(t, gap):
            if t[run].max() - t[run].min() >= min_length:
                out.append(np.concatenate([c + t[run].min() * t_dir, c + t[run].max() * t_dir]))
                used[inl[run]] = True
        if not used.any():  # only short pieces on the best line: drop them and go on
            used[inl] = True
        pts = pts[~used]
    return np.array(out) if out else np.zeros((0, 4))
