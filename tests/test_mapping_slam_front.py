"""The SLAM front end where local matching breaks down: a furnished room and a scanner noisy
enough that most of the reference has no line-like neighbourhood, where a right match must not
be called a failure (each failure leaves a keyframe to odometry, blurs the next reference, and
the next match fails too)."""

from __future__ import annotations

import itertools

import numpy as np
from scripted_drive import dead_end_corridor, scripted_drive

from bimloc.core import se2
from bimloc.mapping.config import MatchConfig
from bimloc.mapping.metrics import trajectory_error
from bimloc.mapping.scanmatch import Reference, icp, voxel_filter
from bimloc.mapping.slam import run_slam
from bimloc.sim.config import LidarConfig, OdometryConfig


def _corridor(noise: float, script, odometry: OdometryConfig, seed: int):
    return scripted_drive(
        dead_end_corridor(),
        (1.5, 0.7, 0.0),
        script,
        odometry,
        seed=seed,
        lidar=LidarConfig(dropout_prob=0.01, rate=10.0, noise_sigma=noise),
        yaw_rate=0.8,
    )


def _furnished_room(rng: np.random.Generator, noise: float) -> np.ndarray:
    """A 6 x 4 m room's walls (every 2 cm) and four plants (0.6 m blobs of leaves, nothing
    line-like in them), with ``noise`` (m) on every point."""
    t = np.arange(0.0, 1.0, 0.005)[:, None]
    corners = np.array([[0, 0], [6, 0], [6, 4], [0, 4], [0, 0]], float)
    walls = np.concatenate([a + t * (b - a) for a, b in itertools.pairwise(corners)])
    leaves = [c + rng.normal(0, 0.3, (1500, 2)) for c in ([1.5, 1.0], [4.5, 3.0], [3.0, 2.0], [1.2, 3.0])]
    pts = np.concatenate([walls, *leaves])
    return pts + rng.normal(0, noise, pts.shape)


def test_a_right_match_in_a_furnished_room_is_consistent_though_few_points_are_on_walls() -> None:
    rng = np.random.default_rng(4)
    cfg = MatchConfig()
    ref = Reference.build(_furnished_room(rng, 0.005), voxel=0.05)
    rel = np.array([0.12, -0.05, 0.03])  # the source scan's pose in the reference frame
    src = voxel_filter(se2.to_frame(rel, _furnished_room(rng, 0.005)), 0.05)
    m = icp(src, ref, se2.compose(rel, np.array([0.03, 0.02, -0.01])), cfg)
    e = se2.between(rel, m.pose)
    assert np.hypot(e[0], e[1]) < 0.01 and abs(e[2]) < np.radians(0.2)  # the match is right...
    assert m.overlap > 0.9 and m.consistent(cfg)  # ...and lands on the reference...
    assert m.inlier_ratio < cfg.min_inlier_ratio and not m.good(cfg), (
        m.inlier_ratio
    )  # ...which the share of points on line-like neighbourhoods misses


def test_slam_with_a_noisy_scanner_keeps_matching_through_a_u_turn() -> None:
    # 3 cm range noise: half the reference's neighbourhoods are not line-like at a 5 cm voxel
    script = [("go", 13.7), ("turn", np.pi), ("go", 12.0)]
    d = _corridor(0.03, script, OdometryConfig(yaw_scale_error=0.02), seed=0)
    r = run_slam(d.seq, origin=d.truth[0])
    # refused because the pin turned them: odometry's by design (tests/test_mapping_degeneracy.py)
    assert r.local_failures - r.pin_turned <= 2  # 40 when a low line-like share is a failure
    assert r.pin_turned <= 2
    assert trajectory_error(r.poses, d.truth[r.keyframes])["ate_rmse_m"] < 0.2  # 36 cm when matches fail
