"""Shortest drivable paths through a storey's free space, on a grid.

The free region (robot-centre space: walls grown by the robot radius, see
:func:`bimloc.sim.trajectory.free_region`) is rasterised; a path is a Dijkstra shortest path over
the 8-connected cells, each step costing its length times ``1 + KEEP_OFF / clearance``, so the
robot keeps to the middle of corridors and doors instead of grazing the jambs, as a tele-operated
run would. Paths are then smoothed and checked against the walls again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import LineString, Polygon

from bimloc.core.errors import BimlocError

KEEP_OFF = 0.3  # m: how strongly a path keeps away from walls (cost weight of 1/clearance)
STEPS = ((0, 1), (1, 0), (1, 1), (1, -1))  # half of the 8-neighbourhood (the graph is undirected)


@dataclass(frozen=True)
class FreeGrid:
    """Cells of ``res`` metres whose centres lie in the free region; ``clear`` is each cell's
    distance to the region's edge (m), so robot radius + ``clear`` is its distance to a wall."""

    x0: float
    y0: float
    res: float
    inside: np.ndarray  # (H, W) bool, row = y
    clear: np.ndarray  # (H, W) m
    graph: object  # scipy CSR adjacency over flat cell indices

    def centre(self, flat: np.ndarray) -> np.ndarray:
        """Storey-frame centres ``(n, 2)`` of flat cell indices."""
        r, c = np.divmod(np.asarray(flat), self.inside.shape[1])
        return np.column_stack([self.x0 + (c + 0.5) * self.res, self.y0 + (r + 0.5) * self.res])

    def cell(self, xy: np.ndarray) -> int:
        """The free cell nearest to ``xy`` (flat index)."""
        cells = np.flatnonzero(self.inside)
        d = np.hypot(*(self.centre(cells) - np.asarray(xy, float)[:2]).T)
        return int(cells[np.argmin(d)])

    def distances(self, source: int) -> tuple[np.ndarray, np.ndarray]:
        """Path cost from ``source`` to every cell and the predecessor of each on its path."""
        dist, pred = dijkstra(self.graph, directed=False, indices=source, return_predecessors=True)
        return dist, pred


def free_grid(region: Polygon, res: float) -> FreeGrid:
    """Rasterise the free region at ``res`` and build the path graph over its cells."""
    x0, y0, x1, y1 = region.bounds
    w, h = int(np.ceil((x1 - x0) / res)) + 1, int(np.ceil((y1 - y0) / res)) + 1
    xs = x0 + (np.arange(w) + 0.5) * res
    ys = y0 + (np.arange(h) + 0.5) * res
    gx, gy = np.meshgrid(xs, ys)
    shapely.prepare(region)
    inside = shapely.contains_xy(region, gx, gy)
    if not inside.any():
        raise BimlocError(f"trajectory: the free space has no {res} m cell to plan a route on")
    # padded: the bounding box's edge is the region's edge too
    clear = ndimage.distance_transform_edt(np.pad(inside, 1))[1:-1, 1:-1] * res
    flat = np.arange(w * h).reshape(h, w)
    rows, cols, wts = [], [], []
    for dr, dc in STEPS:
        sa, sb = _shifted(h, w, dr, dc)
        ok = inside[sa] & inside[sb]
        ia, ib = flat[sa][ok], flat[sb][ok]
        step = res * np.hypot(dr, dc)
        c = 0.5 * (clear.flat[ia] + clear.flat[ib])
        rows.append(ia)
        cols.append(ib)
        wts.append(step * (1.0 + KEEP_OFF / np.maximum(c, 0.5 * res)))
    n = w * h
    graph = coo_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return FreeGrid(float(x0), float(y0), res, inside, clear, graph.tocsr())


def _shifted(h: int, w: int, dr: int, dc: int) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """Slices of cells ``(r, c)`` and of their neighbours ``(r + dr, c + dc)``, both on the grid."""
    a = (slice(max(0, -dr), h - max(0, dr)), slice(max(0, -dc), w - max(0, dc)))
    b = (slice(max(0, dr), h + min(0, dr)), slice(max(0, dc), w + min(0, dc)))
    return a, b


def trace(pred: np.ndarray, source: int, target: int) -> np.ndarray:
    """Flat cells from ``source`` to ``target`` along the predecessors (empty if unreachable)."""
    out = [target]
    while out[-1] != source:
        p = pred[out[-1]]
        if p < 0:
            return np.zeros(0, np.int64)
        out.append(int(p))
    return np.array(out[::-1])


def smooth_path(pts: np.ndarray, obstacles: shapely.Geometry, min_gap: float, window: float) -> np.ndarray:
    """A moving average of ``pts`` over ``window`` metres (ends fixed), halved until the path
    keeps ``min_gap`` from every obstacle; the raw cell path where no smoothing does."""
    dense = resample(pts, 0.05)
    for n in (int(window / 0.05), int(window / 0.1), int(window / 0.2), 0):
        if n < 3:
            cand = dense
        else:
            k = np.ones(n) / n
            pad = np.vstack([np.repeat(dense[:1], n, 0), dense, np.repeat(dense[-1:], n, 0)])
            cand = np.column_stack([np.convolve(pad[:, j], k, mode="same")[n:-n] for j in range(2)])
            cand[0], cand[-1] = dense[0], dense[-1]
        if len(cand) < 2 or LineString(cand).distance(obstacles) >= min_gap:
            return cand
    return dense


def resample(pts: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` metres along a polyline (its ends kept)."""
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return pts[:1]
    d = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / step)) + 1))
    return np.column_stack([np.interp(d, s, pts[:, 0]), np.interp(d, s, pts[:, 1])])
