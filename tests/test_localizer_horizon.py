"""The moving horizon on its own: odometry alone reproduces the odometry chain from the initial
pose, dropping keyframes keeps what they knew, and the variable keys never collide."""

from __future__ import annotations

import gtsam
import numpy as np

from bimloc.core import se2
from bimloc.localizer.config import HorizonConfig, NoiseConfig
from bimloc.localizer.horizon import Horizon, L, X, odometry_sigmas, offset_key

START = np.array([1.0, 2.0, 0.3])
NUDGE = np.array([0.05, -0.05, 0.01])  # the guess is a little off, as a real one is


def chain(n: int) -> list[np.ndarray]:
    """Odometry poses of a robot driving 0.5 m and turning 0.1 rad per step (odometry frame)."""
    out = [np.array([5.0, -3.0, 1.0])]
    for _ in range(n - 1):
        out.append(se2.compose(out[-1], np.array([0.5, 0.0, 0.1])))
    return out


def drive(h: Horizon, odom: list[np.ndarray]) -> list[np.ndarray]:
    est = []
    for i, o in enumerate(odom):
        guess = START if i == 0 else se2.compose(est[-1], se2.between(odom[i - 1], o)) + NUDGE
        h.add(i, float(i), o, guess, [])
        est.append(h.optimise())
        h.truncate()
    return est


def expected(odom: list[np.ndarray]) -> list[np.ndarray]:
    return [se2.compose(START, se2.between(odom[0], o)) for o in odom]


def test_odometry_alone_follows_the_chain_from_the_initial_pose() -> None:
    odom = chain(6)
    est = drive(Horizon(NoiseConfig(), HorizonConfig(covariance=False)), odom)
    for got, want in zip(est, expected(odom), strict=True):
        assert np.allclose(got[:2], want[:2], atol=1e-6) and abs(se2.wrap(got[2] - want[2])) < 1e-6


def test_dropped_keyframes_leave_their_knowledge_behind() -> None:
    """A horizon of at most 4 poses (drops in batches of 2) ends where the unbounded one does,
    and the uncertainty it reports grows along the chain instead of resetting."""
    odom = chain(12)
    cfg = HorizonConfig(min_poses=2, max_poses=4, drop_batch=2)
    h = Horizon(NoiseConfig(), cfg)
    est = drive(h, odom)
    assert len(h.frames) <= cfg.max_poses
    assert np.allclose(est[-1][:2], expected(odom)[-1][:2], atol=1e-6)
    assert h.frames[-1].cov is not None
    first = Horizon(NoiseConfig(), cfg)
    drive(first, odom[:2])
    assert np.trace(h.frames[-1].cov[:2, :2]) > np.trace(first.frames[-1].cov[:2, :2])


def test_keys_of_poses_points_and_offsets_are_distinct() -> None:
    keys = {X(3), L(3), offset_key(3)}
    assert len(keys) == 3
    assert gtsam.Symbol(offset_key(7)).chr() == ord("o") and gtsam.Symbol(offset_key(7)).index() == 7


def test_odometry_sigmas_grow_with_distance_and_turn() -> None:
    cfg = NoiseConfig()
    still = odometry_sigmas(np.zeros(3), cfg)
    assert np.allclose(still, cfg.odom_floor)
    moved = odometry_sigmas(np.array([2.0, 0.0, 0.5]), cfg)
    assert np.all(moved >= still) and moved[0] == cfg.odom_translation * 2.0
