"""A degenerate local match re-run with its weak direction pinned must not write a heading the
pin bent: a sparse scan (a short wall ahead, a stub a few points long beside it) turned on the
spot, with odometry 10 cm off along the wall, the direction only the stub's points fix."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bimloc.core import se2
from bimloc.mapping import degeneracy
from bimloc.mapping.config import MatchConfig, SlamConfig
from bimloc.mapping.scans import ScanSequence
from bimloc.mapping.slam import Mapper


def _scene() -> np.ndarray:
    """A 0.65 m wall 1 m ahead (y = 1, 26 returns) and a 0.35 m stub at x = 1 (8 returns face x)."""
    wall = np.stack([np.arange(-0.325, 0.325, 0.025), np.ones(26)], 1)
    stub = np.stack([np.ones(8), np.linspace(0.6, 0.95, 8)], 1)
    return np.concatenate([wall, stub])


def _mapper(cfg: SlamConfig) -> tuple[Mapper, np.ndarray]:
    truth = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.15]])  # a keyframe's turn on the spot
    odom = np.array([[0.0, 0.0, 0.0], [-0.12, 0.0, 0.15]])  # ...that odometry slid 12 cm along x
    seq = ScanSequence(
        np.array([0.0, 0.1]), odom, np.full((2, 4), np.inf), np.linspace(-1, 1, 4), np.zeros(3), 30.0
    )
    m = Mapper(seq, cfg, MatchConfig(), truth[0])
    world = _scene()
    rng = np.random.default_rng(0)
    m.pts = [se2.to_frame(p, world) + rng.normal(0, 0.003, world.shape) for p in truth]
    return m, truth


def test_a_pinned_rematch_whose_heading_follows_the_pin_is_no_match() -> None:
    cfg = replace(SlamConfig(), submap=1, submap_length=0.0)
    m, truth = _mapper(cfg)
    m.local(1)
    assert m.result.degenerate == 1  # the match slid along the stub's direction: pinned, re-run
    assert m.result.local_failures == m.result.pin_turned == 1  # its heading moved with the pin: odometry's there
    assert abs(np.degrees(se2.wrap(m.poses[1, 2] - truth[1, 2]))) < 0.5


def test_without_the_check_the_pinned_heading_is_written_bent() -> None:
    m, truth = _mapper(replace(SlamConfig(), submap=1, submap_length=0.0, pin_heading_sigmas=np.inf))
    m.local(1)
    assert m.result.degenerate == 1 and m.result.local_failures == 0
    assert abs(np.degrees(se2.wrap(m.poses[1, 2] - truth[1, 2]))) > 2.0


def test_a_heading_the_pin_leaves_alone_is_kept() -> None:
    info = np.diag([1e4, 1e4, 1e4])
    weak = np.array([[1.0, 0.0]])
    assert not degeneracy.heading_follows_pin(np.zeros(3), np.array([0.0, 0.0, 0.02]), info, weak, 3.0)
    assert degeneracy.heading_follows_pin(np.zeros(3), np.array([0.0, 0.0, 0.04]), info, weak, 3.0)
