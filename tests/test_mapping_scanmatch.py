"""Scan matching and the occupancy evidence on hand-made geometry."""

from __future__ import annotations

import itertools

import numpy as np

from bimloc.core import se2
from bimloc.mapping.config import GridConfig, MatchConfig
from bimloc.mapping.grid import beams, build_grid
from bimloc.mapping.scanmatch import Reference, correlative, icp, match
from bimloc.mapping.scans import ScanSequence


def room(n: int = 400) -> np.ndarray:
    """Outline of an L-shaped room, points every few cm."""
    ring = np.array([[0, 0], [8, 0], [8, 3], [4, 3], [4, 6], [0, 6], [0, 0]], float)
    pts = [np.linspace(a, b, n // 6, endpoint=False) for a, b in itertools.pairwise(ring)]
    return np.concatenate(pts)


def test_icp_recovers_a_small_motion() -> None:
    ref = Reference.build(room())
    true = np.array([0.12, -0.08, 0.05])
    src = se2.from_frame(se2.inverse(true), room(380) + np.random.default_rng(0).normal(0, 0.005, (378, 2)))
    m = icp(src, ref, np.zeros(3), MatchConfig())
    assert np.abs(m.pose[:2] - true[:2]).max() < 0.01 and abs(m.pose[2] - true[2]) < 0.005
    assert m.good(MatchConfig())


def test_correlative_search_reaches_beyond_icp_basin() -> None:
    cfg = MatchConfig()
    ref = Reference.build(room())
    true = np.array([0.7, 0.5, 0.4])
    src = se2.from_frame(se2.inverse(true), room(380))
    start, score = correlative(src, ref.points, np.zeros(3), 1.0, 0.5, cfg)
    assert np.abs(start[:2] - true[:2]).max() < 0.1 and score > 0.5
    m = match(src, ref, np.zeros(3), cfg, 1.0, 0.5)
    assert np.abs(m.pose - true).max() < 0.01


def test_corridor_information_is_weak_along_the_corridor() -> None:
    x = np.linspace(0, 20, 400)
    corridor = np.concatenate([np.stack([x, np.zeros_like(x)], 1), np.stack([x, np.full_like(x, 2.0)], 1)])
    ref = Reference.build(corridor)
    m = icp(
        corridor[(corridor[:, 0] > 5) & (corridor[:, 0] < 15)], ref, np.array([0.0, 0.05, 0.0]), MatchConfig()
    )
    w, v = np.linalg.eigh(m.information)
    assert abs(v[0, 0]) > 0.99  # the weakest direction is x, along the corridor
    assert w[0] < 1e-3 * w[-1]


def _seq(ranges: np.ndarray, angles: np.ndarray) -> ScanSequence:
    n = len(ranges)
    return ScanSequence(np.arange(n, dtype=float), np.zeros((n, 3)), ranges, angles, np.zeros(3), 30.0)


def test_grid_hits_passes_and_dynamic_cells() -> None:
    angles = np.array([0.0])
    # 20 scans see a wall at 3 m; in 2 of them a person stands at 1.5 m
    r = np.full((20, 1), 3.0)
    r[:2] = 1.5
    seq = _seq(r, angles)
    g = build_grid(beams(seq, np.zeros((20, 3)), 12.0), GridConfig())
    assert g.lookup(g.hits, np.array([[3.02, 0.01]]))[0] == 18
    assert g.lookup(g.passes, np.array([[1.52, 0.01]]))[0] >= 18
    static = g.lookup(g.static(), np.array([[3.02, 0.01], [1.52, 0.01]]))
    assert static.tolist() == [True, False]  # the wall is structure, the person is not


def test_no_return_beams_are_no_evidence_far_returns_are_free_space() -> None:
    # +inf (no return: a dropout), NaN (erroneous), and a return from 20 m (beyond max_free)
    r = np.array([[np.inf, np.nan, 20.0]])
    seq = _seq(r, np.array([0.0, np.pi / 2, np.pi]))
    b = beams(seq, np.zeros((1, 3)), 5.0)
    assert len(b.length) == 2 and not b.hit.any() and b.returned.tolist() == [False, True]
    g = build_grid(b, GridConfig())
    assert g.hits.sum() == 0 and g.lookup(g.passes, np.array([[4.0, 0.01]]))[0] == 0
    assert g.lookup(g.passes, np.array([[-4.0, 0.01]]))[0] >= 1


def test_line_map_finds_the_walls_of_a_room() -> None:
    from bimloc.mapping.lines import line_map

    # a 6 m x 4 m room seen from its centre by 40 scans of 360 beams
    ang = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    c, s = np.cos(ang), np.sin(ang)
    with np.errstate(divide="ignore"):
        r = np.minimum(np.where(c != 0, 3.0 / np.abs(c), np.inf), np.where(s != 0, 2.0 / np.abs(s), np.inf))
    seq = _seq(np.tile(r, (40, 1)), ang)
    g = build_grid(beams(seq, np.zeros((40, 3)), 12.0), GridConfig())
    lines = line_map(g)
    length = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1])
    long = lines[length > 3.0]
    assert len(long) == 4  # the four walls, each nearly whole
    assert np.all(length[length > 3.0] > 3.5)
