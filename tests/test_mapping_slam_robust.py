"""SLAM where drives break it: a U-turn on the spot at a dead end with 2 % rotation-scale
odometry error, a corridor whose axis a handful of points pin, a wrong loop edge the optimised
map disagrees with, a swept scan taken while turning, and small_gicp as an independent
registration oracle for our matcher."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scripted_drive import dead_end_corridor, scripted_drive

from bimloc.core import se2
from bimloc.mapping import degeneracy
from bimloc.mapping.config import GridConfig, MatchConfig, SlamConfig
from bimloc.mapping.grid import beams, build_grid
from bimloc.mapping.lines import line_map
from bimloc.mapping.metrics import trajectory_error
from bimloc.mapping.scanmatch import Reference, icp, voxel_filter
from bimloc.mapping.slam import run_slam
from bimloc.sim.config import LidarConfig, OdometryConfig


def _u_turn(seed: int):
    return scripted_drive(
        dead_end_corridor(),
        (1.5, 0.7, 0.0),
        [("go", 13.7), ("turn", np.pi), ("go", 12.0)],
        OdometryConfig(yaw_scale_error=0.02),
        seed=seed,
        lidar=LidarConfig(dropout_prob=0.01, rate=25.0),
        yaw_rate=0.8,
    )


def axis_share(lines: np.ndarray, tol_deg: float) -> float:
    """Share of the line map's length within ``tol_deg`` of the 0/90 degree axes."""
    length = np.hypot(lines[:, 2] - lines[:, 0], lines[:, 3] - lines[:, 1])
    ang = np.degrees(np.arctan2(lines[:, 3] - lines[:, 1], lines[:, 2] - lines[:, 0])) % 90
    dev = np.minimum(ang, 90 - ang)
    return float(length[dev <= tol_deg].sum() / length.sum())


@pytest.mark.parametrize("seed", [0, 1])
def test_u_turn_on_the_spot_keeps_the_map_straight(seed: int) -> None:
    d = _u_turn(seed)
    # the scanner sees through the exterior door at the dead end: during the turn little is left
    r = run_slam(d.seq, origin=d.truth[0])
    truth = d.truth[r.keyframes]
    yaw = np.degrees(np.abs(np.angle(np.exp(1j * (r.poses[:, 2] - truth[:, 2])))))
    assert yaw.max() < 1.5, f"heading off by {yaw.max():.2f} deg"
    odo_yaw = np.degrees(np.abs(np.angle(np.exp(1j * (d.seq.odom[-1, 2] - d.truth[-1, 2] + d.truth[0, 2])))))
    assert odo_yaw > 3.0  # the odometry alone would bend the map (2 % of the half turn and more)
    lines = line_map(build_grid(beams(r.scans, r.poses, 12.0), GridConfig()))
    assert axis_share(lines, 3.0) > 0.95
    assert trajectory_error(r.poses, truth)["ate_rmse_m"] < 0.05


def test_a_corridor_axis_pinned_by_a_few_points_is_weak() -> None:
    x = np.arange(0.0, 20.0, 0.05)
    walls = np.concatenate([np.stack([x, np.zeros_like(x)], 1), np.stack([x, np.full_like(x, 1.4)], 1)])
    jamb = np.stack([np.full(4, 10.0), np.linspace(1.25, 1.4, 4)], 1)  # 15 cm of door jamb
    ref = Reference.build(np.concatenate([walls, jamb]))
    src = np.concatenate([walls[(walls[:, 0] > 6) & (walls[:, 0] < 14)], jamb])
    m = icp(src, ref, np.array([0.0, 0.03, 0.01]), MatchConfig())
    cfg = SlamConfig()
    weak = degeneracy.weak_directions(m.information, m.support, cfg.degenerate_sigma, cfg.degenerate_support)
    assert len(weak) == 1 and abs(weak[0, 0]) > 0.99  # the axis, although the jamb gives it information
    info = degeneracy.without(m.information, weak)
    assert np.abs(info @ np.array([1.0, 0.0, 0.0])).max() < 1e-6 * np.abs(m.information).max()
    assert info[1, 1] > 0.5 * m.information[1, 1]  # across the corridor it stays as certain


def test_our_matcher_agrees_with_small_gicp_on_a_pair_of_scans() -> None:
    small_gicp = pytest.importorskip("small_gicp")
    d = _u_turn(3)
    seq = d.seq
    a, b = 40, 52  # two scans 0.45 m apart on the way down the corridor, doors on both sides
    pa, pb = (voxel_filter(seq.points(i), 0.05) for i in (a, b))
    truth = se2.between(d.truth[a], d.truth[b])
    odo = se2.between(seq.odom[a], seq.odom[b])
    ours = icp(pb, Reference.build(pa), odo, MatchConfig())

    def lift(p: np.ndarray) -> np.ndarray:  # 2D scans as walls 0.6 m high, so GICP sees planes
        return np.concatenate(
            [np.column_stack([p, np.full(len(p), z)]) for z in (-0.3, -0.15, 0.0, 0.15, 0.3)]
        )

    guess = np.eye(4)
    guess[:2, :2] = [[np.cos(odo[2]), -np.sin(odo[2])], [np.sin(odo[2]), np.cos(odo[2])]]
    guess[:2, 3] = odo[:2]
    res = small_gicp.align(
        lift(pa),
        lift(pb),
        guess,
        registration_type="GICP",
        downsampling_resolution=0.05,
        max_correspondence_distance=0.5,
    )
    found = res.T_target_source
    theirs = np.array([found[0, 3], found[1, 3], np.arctan2(found[1, 0], found[0, 0])])
    assert res.converged
    for est in (ours.pose, theirs):
        e = se2.between(truth, est)
        assert np.hypot(e[0], e[1]) < 0.02 and abs(e[2]) < np.radians(0.3)
    e = se2.between(theirs, ours.pose)
    assert np.hypot(e[0], e[1]) < 0.015 and abs(e[2]) < np.radians(0.2)


def test_a_wrong_loop_edge_is_removed_by_its_residual_and_its_stretch_distrusted() -> None:
    from bimloc.mapping.config import CheckConfig
    from bimloc.mapping.selfcheck import loop_distrust
    from bimloc.mapping.slam import Mapper

    d = scripted_drive(
        dead_end_corridor(),
        (1.5, 0.7, 0.0),
        [("go", 8.0)],
        OdometryConfig(yaw_scale_error=0.02),
        seed=5,
        lidar=LidarConfig(dropout_prob=0.01, rate=10.0),
    )
    cfg = SlamConfig()
    kf = d.seq.keyframes(cfg.min_move, cfg.min_turn)
    truth = d.truth[kf]
    m = Mapper(d.seq.subset(kf), cfg, MatchConfig(), truth[0])
    for k in range(1, len(kf)):
        m.local(k)
    last = len(kf) - 1
    info = np.diag([1e4, 1e4, 1e5])  # as sure as a good match claims to be
    right = se2.between(truth[2], truth[last - 2])
    wrong = se2.compose(se2.between(truth[5], truth[last]), np.array([0.6, -0.3, 0.05]))
    m.add_loop((2, last - 2, right, info))
    m.add_loop((5, last, wrong, info))
    m.optimise(last)
    res = {(r.j, r.k): r for r in m.residuals()}
    assert (5, last) not in m.result.loops and not res[(5, last)].accepted
    assert res[(5, last)].translation > 0.3
    assert (2, last - 2) in m.result.loops and res[(2, last - 2)].translation < 0.05
    assert trajectory_error(m.poses, truth)["ate_rmse_m"] < 0.05  # the wrong edge left no mark
    bad, why = loop_distrust(len(kf), list(res.values()), CheckConfig())
    assert bad[last] and bad[5] and not bad[last // 2] and len(why) == 1 and f"5->{last}" in why[0]


def test_a_swept_scan_taken_turning_is_deskewed_onto_the_walls() -> None:
    from bimloc.mapping.scans import ScanSequence

    # a 4 x 4 m room, the robot turning on the spot at 0.6 rad/s and moving 0.5 m/s while the
    # scanner sweeps 270 degrees in 18.75 ms
    beams, sweep, w, v = 1081, 0.01875, 0.6, 0.5
    angles = np.linspace(-0.75 * np.pi, 0.75 * np.pi, beams)
    bt = np.arange(beams) * sweep / beams
    pose = np.column_stack([0.3 + v * bt, np.full(beams, 0.2), w * bt])  # base at each beam's instant
    a = pose[:, 2] + angles
    d = np.column_stack([np.cos(a), np.sin(a)])
    with np.errstate(divide="ignore"):
        t = np.where(d > 0, (2.0 - pose[:, :2]) / d, (-2.0 - pose[:, :2]) / d)
    ranges = t.min(1)[None, :]
    seq = ScanSequence(np.zeros(1), np.zeros((1, 3)), ranges, angles, np.zeros(3), 30.0)
    swept = replace(seq, beam_time=bt, twist=np.array([[v, 0.0, w]]))

    def off_wall(s: ScanSequence) -> float:  # distance of the returns from the room's walls
        p = s.points(0) + np.array([0.3, 0.2])
        return float(np.abs(2.0 - np.abs(p)).min(1).max())

    assert off_wall(seq) > 0.015  # the shear: a centimetre and more at 2-3 m
    assert off_wall(swept) < 5e-4
