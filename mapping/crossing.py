"""Which beams crossed a modelled surface, and what each crossing proves. Only a beam that
*returned* from well beyond the surface, having met it at a useful angle, shows the space at the
surface to be free:

- ``dropout``: no return (+inf). The scanner says nothing about where the beam ended: a dark or
  shiny surface right at the modelled wall gives exactly this. Never evidence.
- ``grazing``: the beam met the surface line at more than ``max_incidence`` from its normal. A
  few centimetres of alignment or map error move such a crossing by decimetres along the wall,
  or make a beam that ran just in front of the wall look as if it went through.
- ``short``: the return lies less than ``band`` behind the surface (along its normal): that is
  the surface itself, displaced, not free space.
- ``through``: the evidence that something is not there (glass, a missing wall).

Beams are placed in the storey frame (:class:`bimloc.mapping.grid.Beams`); each crossing keeps
its scan, so a verdict can ask from how many viewpoints a surface was crossed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from bimloc.mapping.grid import Beams

THROUGH, DROPOUT, GRAZING, SHORT = range(4)
KINDS = ("through", "dropout", "grazing", "short")


@dataclass(frozen=True)
class BeamIndex:
    """The beams with their scans' origins in a k-d tree, so a surface only looks at the beams
    of scans close enough to reach it. Beams are ordered by scan."""

    beams: Beams
    origins: np.ndarray  # (K, 2) laser origin of each scan that has beams, storey frame (m)
    starts: np.ndarray  # (K,) first beam of each of those scans
    stops: np.ndarray  # (K,) one past the last
    tree: cKDTree
    reach: float  # the longest traced beam (m)

    @classmethod
    def build(cls, b: Beams) -> BeamIndex:
        """The index of ``b``'s scans by where they were cast from (a k-d tree of scan origins), with
        the longest beam as the search reach."""
        if not len(b.scan):
            z = np.zeros(0, int)
            return cls(b, np.zeros((0, 2)), z, z, cKDTree(np.zeros((1, 2))), 0.0)
        starts = np.flatnonzero(np.r_[True, np.diff(b.scan) != 0])
        stops = np.r_[starts[1:], len(b.scan)]
        origins = b.origin[starts]
        return cls(b, origins, starts, stops, cKDTree(origins), float(b.length.max()))

    def near(self, centre: np.ndarray, radius: float) -> np.ndarray:
        """Indices of the beams of scans whose origin is within ``radius`` of ``centre``."""
        if not len(self.origins):
            return np.zeros(0, int)
        k = np.asarray(self.tree.query_ball_point(centre, r=radius), int)
        if not len(k):
            return np.zeros(0, int)
        n = self.stops[k] - self.starts[k]
        first = np.repeat(self.starts[k] - np.cumsum(n) + n, n)
        return first + np.arange(n.sum())


@dataclass(frozen=True)
class Crossings:
    """The beams that crossed one straight surface."""

    position: np.ndarray  # (C,) where along the surface, from its start (m)
    kind: np.ndarray  # (C,) THROUGH | DROPOUT | GRAZING | SHORT
    scan: np.ndarray  # (C,) scan the beam belongs to
    origin: np.ndarray  # (C, 2) where it was cast from, storey frame (m)

    def counts(self) -> dict[str, int]:
        """How many crossing beams of each kind (:data:`KINDS`)."""
        c = np.bincount(self.kind, minlength=len(KINDS))
        return {k: int(c[i]) for i, k in enumerate(KINDS)}


def crossings(a: np.ndarray, b: np.ndarray, index: BeamIndex, band: float, max_incidence: float) -> Crossings:
    """Every beam whose traced part crosses the segment ``a``-``b`` (storey frame, m), with its
    kind. ``band``: a return closer than this behind the surface is the surface (m);
    ``max_incidence``: beams farther than this from the surface normal are grazing (rad)."""
    d = b - a
    seg_len = float(np.hypot(*d))
    u = d / max(seg_len, 1e-12)
    idx = index.near((a + b) / 2, seg_len / 2 + index.reach)
    bm = index.beams
    o, v, length = bm.origin[idx], bm.direction[idx], bm.length[idx]
    w = a - o
    den = v[:, 0] * u[1] - v[:, 1] * u[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * u[1] - w[:, 1] * u[0]) / den  # along the beam
        s = (w[:, 0] * v[:, 1] - w[:, 1] * v[:, 0]) / den  # along the surface
    ok = (np.abs(den) > 1e-9) & (t > 0) & (t < length) & (s >= 0) & (s <= seg_len)
    idx, t, s, cosinc = idx[ok], t[ok], s[ok], np.abs(den[ok])  # |v x u| = |v . n|
    behind = (bm.length[idx] - t) * cosinc
    kind = np.full(len(idx), THROUGH)
    kind[behind < band] = SHORT
    kind[cosinc < np.cos(max_incidence)] = GRAZING
    kind[~bm.returned[idx]] = DROPOUT
    return Crossings(s, kind, bm.scan[idx], bm.origin[idx])


def spread(origins: np.ndarray) -> float:
    """How far apart the viewpoints are: the extent of the origins along their main axis (m).
    One robot standing still, or one scan, gives 0."""
    if len(origins) < 2:
        return 0.0
    c = origins - origins.mean(0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    p = c @ vt[0]
    return float(p.max() - p.min())
