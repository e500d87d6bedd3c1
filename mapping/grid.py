"""Occupancy evidence from optimised poses: per cell, how many beams ended in it (hits) and how
many passed through it (passes), by vectorised ray sampling. Log-odds follow from the counts;
the counts themselves also say which cells are *dynamic* (occupied in a few observations, free
in many: people walking by), which must not become structure."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bimloc.core import se2
from bimloc.mapping.config import GridConfig
from bimloc.mapping.scans import ScanSequence


@dataclass(frozen=True)
class Beams:
    """Every beam of every scan in one frame: origin, unit direction, traced length, hit flag."""

    origin: np.ndarray  # (M, 2)
    direction: np.ndarray  # (M, 2)
    length: np.ndarray  # (M,)
    hit: np.ndarray  # (M,) bool: the beam returned within max_free (length is its range)
    scan: np.ndarray  # (M,) scan index
    returned: np.ndarray  # (M,) bool: the beam returned at all (else +inf: no return)
    # (M,) the measured range of a returned beam (m), also beyond max_free; None = ``length``
    reach: np.ndarray | None = None

    @property
    def endpoints(self) -> np.ndarray:
        return self.origin + self.direction * self.length[:, None]

    @property
    def far(self) -> np.ndarray:
        """(M,) bool: returned from beyond ``max_free`` (traced as free only that far, no hit)."""
        if self.reach is None:
            return np.zeros(len(self.length), bool)
        return self.returned & ~self.hit & (self.reach > self.length)

    def far_endpoints(self) -> np.ndarray:
        """(F, 2) where the :attr:`far` returns ended (map frame, m)."""
        f = self.far
        if self.reach is None:
            return np.zeros((0, 2))
        return self.origin[f] + self.direction[f] * self.reach[f][:, None]


def beams(seq: ScanSequence, poses: np.ndarray, max_free: float) -> Beams:
    """Beams of ``seq`` placed with ``poses`` (one per scan, base frame -> map frame)."""
    n, b = seq.ranges.shape
    o = np.empty((n, b, 2))
    ang = np.empty((n, b))
    for i in range(n):  # where the laser was when each beam was measured (a sweep moves it)
        origin, a = seq.beam_origins(i)
        o[i] = se2.from_frame(poses[i], origin)
        ang[i] = poses[i, 2] + a
    r = seq.ranges
    hit = np.isfinite(r) & (r > 0.05) & (r <= seq.max_range)
    returned = hit.copy()
    length = np.where(hit, r, max_free)
    keep = hit | ~np.isnan(r)  # NaN = erroneous measurement: no evidence at all
    # a return farther than max_free is still free space up to there, but no hit of the grid's:
    # the comparison weighs it by its error along each surface (compare.evidence)
    far = hit & (length > max_free)
    length = np.minimum(length, max_free)
    hit = hit & ~far
    reach = np.where(returned, r, np.inf)
    d = np.stack([np.cos(ang), np.sin(ang)], -1)
    sc = np.broadcast_to(np.arange(n)[:, None], (n, b))
    return Beams(o[keep], d[keep], length[keep], hit[keep], sc[keep], returned[keep], reach[keep])


@dataclass(frozen=True)
class OccupancyGrid:
    """Beam counts per cell (``resolution`` m, in the frame of the poses the beams came from: the
    SLAM map's, or the storey's once aligned): returns that end in a cell and beams that pass
    through it; log-odds by :class:`GridConfig`'s weights."""

    origin: np.ndarray  # (2,) map coordinates of cell (0, 0)'s lower corner
    resolution: float
    hits: np.ndarray  # (W, H) int: beams ending in the cell
    passes: np.ndarray  # (W, H) int: beams passing through the cell
    config: GridConfig

    @property
    def log_odds(self) -> np.ndarray:
        return self.config.l_hit * self.hits + self.config.l_miss * self.passes

    def cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices (i, j) of points and whether they fall inside the grid."""
        ij = np.floor((np.asarray(xy) - self.origin) / self.resolution).astype(np.int64)
        inside = (
            (ij[..., 0] >= 0)
            & (ij[..., 1] >= 0)
            & (ij[..., 0] < self.hits.shape[0])
            & (ij[..., 1] < self.hits.shape[1])
        )
        ij = np.where(inside[..., None], ij, 0)
        return ij[..., 0], ij[..., 1], inside

    def _static(self, hits: np.ndarray, passes: np.ndarray) -> np.ndarray:
        """Occupied consistently over time (walls, furniture), not dynamic: enough hits, and
        hits a large enough share of all the beams that met the cell."""
        c = self.config
        return (hits >= c.min_hits) & (hits >= c.dynamic_ratio * np.maximum(hits + passes, 1))

    def static(self) -> np.ndarray:
        """Cells that are occupied consistently over time (walls, furniture), not dynamic."""
        return self._static(self.hits, self.passes)

    def static_with(self, xy: np.ndarray) -> np.ndarray:
        """Per point of ``xy`` (extra returns not counted in :attr:`hits`, e.g. from beyond
        ``max_free``), whether its cell is static when those returns are counted as hits too."""
        i, j, inside = self.cell(xy)
        extra = np.zeros_like(self.hits)
        np.add.at(extra, (i[inside], j[inside]), 1)
        return inside & self._static(self.hits[i, j] + extra[i, j], self.passes[i, j])

    def centres(self, mask: np.ndarray) -> np.ndarray:
        """Centres (map coordinates, m) of the cells where ``mask`` is set."""
        i, j = np.nonzero(mask)
        return self.origin + (np.stack([i, j], 1) + 0.5) * self.resolution

    def lookup(self, grid: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Values of the per-cell array ``grid`` at points ``xy`` (0 outside the grid)."""
        i, j, inside = self.cell(xy)
        return np.where(inside, grid[i, j], 0)


def build_grid(b: Beams, cfg: GridConfig, chunk: int = 2_000_000) -> OccupancyGrid:
    """Ray sampling at the cell size: each beam counts one pass per sample before its end cell
    (a cell may be sampled twice by one beam; the counts are evidence, not probabilities). A
    beam with no return is not traced: "no return" (a dropout on a dark or shiny surface) is no
    proof that the space along it is free."""
    res = cfg.resolution
    ends = b.endpoints
    pts = np.concatenate([b.origin, ends]) if len(ends) else np.zeros((1, 2))
    origin = pts.min(0) - 2 * res
    far = b.far_endpoints()
    if len(far):  # room for returns from beyond max_free, in whole cells: the same cell edges
        origin = origin - np.ceil(np.maximum(origin - far.min(0), 0.0) / res) * res
        pts = np.concatenate([pts, far])
    shape = tuple(np.ceil((pts.max(0) - origin) / res).astype(int) + 2)
    hits = np.zeros(shape[0] * shape[1], np.int64)
    passes = np.zeros_like(hits)

    def lin(xy: np.ndarray) -> np.ndarray:
        ij = np.floor((xy - origin) / res).astype(np.int64)
        return ij[:, 0] * shape[1] + ij[:, 1]

    he = ends[b.hit]
    hits += np.bincount(lin(he), minlength=hits.size) if len(he) else 0
    nsamp = np.maximum(np.floor(b.length / res).astype(np.int64) - 1, 0)  # stop a cell short of the end
    nsamp[~b.returned] = 0
    start = 0
    while start < len(nsamp):
        stop = start + 1
        csum = np.cumsum(nsamp[start:])
        stop = start + int(np.searchsorted(csum, chunk)) + 1
        sl = slice(start, min(stop, len(nsamp)))
        n = nsamp[sl]
        idx = np.repeat(np.arange(sl.start, sl.stop), n)
        if len(idx):
            first = np.repeat(np.cumsum(n) - n, n)
            k = np.arange(len(idx)) - first + 0.5
            xy = b.origin[idx] + b.direction[idx] * (k * res)[:, None]
            passes += np.bincount(lin(xy), minlength=passes.size)
        start = sl.stop
    return OccupancyGrid(origin, res, hits.reshape(shape), passes.reshape(shape), cfg)
