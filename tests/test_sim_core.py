"""The simulator's physics: scans lie on the as-built geometry, the robot stays in free space,
odometry drifts as configured, the world deviates from the model as configured."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely

from bimloc.sim import SimConfig, simulate
from bimloc.sim.config import Displacement, LidarConfig, OdometryConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.odometry import increments, integrate, simulate_odometry
from bimloc.sim.synthetic import ring_corridor


def _cfg(length: float = 100.0, **world) -> SimConfig:
    return SimConfig(trajectory=TrajectoryConfig(length=length), world=WorldConfig(**world))


@pytest.fixture(scope="module")
def features():
    return ring_corridor()


@pytest.fixture(scope="module")
def loop_run(features):
    """One full loop round the corridor with clutter, partitions and people."""
    return simulate(features, _cfg(clutter=5, extra_partitions=2, people=2), seed=7)


def _rot(q: tuple[float, ...]) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w): an independent path to the mount."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _reproject(run, i: int) -> np.ndarray:
    """Finite returns of scan i in the map frame, from the LaserScan fields and the tf alone."""
    from bimloc.sim.sensor import mount_rpy, quat_from_rpy

    lid = run.config.lidar
    r = run.ranges[i].astype(float)
    ok = np.isfinite(r)
    th = run.angle_min + run.angle_increment * np.flatnonzero(ok)
    p_laser = np.column_stack([r[ok] * np.cos(th), r[ok] * np.sin(th), np.zeros(ok.sum())])
    p_base = p_laser @ _rot(quat_from_rpy(*mount_rpy(lid))).T + np.asarray(lid.mount_xyz)
    x, y, yaw = run.scan_truth[i]
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([x + c * p_base[:, 0] - s * p_base[:, 1], y + s * p_base[:, 0] + c * p_base[:, 1]])


def _surfaces(run) -> shapely.MultiLineString:
    s = run.world.lidar_segments
    return shapely.multilinestrings(np.stack([s[:, :2], s[:, 2:]], axis=1))


@pytest.mark.parametrize("upside_down", [True, False])
def test_scans_reprojected_with_truth_lie_on_the_geometry(features, upside_down):
    lidar = LidarConfig(upside_down=upside_down, mount_yaw=0.1, noise_sigma=0.02)
    run = simulate(features, dataclasses.replace(_cfg(15.0), lidar=lidar), seed=3)
    walls = _surfaces(run)
    pts = np.vstack([_reproject(run, i) for i in range(0, len(run.scan_times), 10)])
    d = shapely.distance(shapely.points(pts), walls)
    assert len(pts) > 50_000
    assert np.percentile(d, 99.9) < 5 * lidar.noise_sigma
    assert abs(np.std(d[d < 0.1]) - 0.6 * lidar.noise_sigma) < 0.4 * lidar.noise_sigma  # |N(0,s)| ~ 0.6 s


def test_the_upside_down_mount_mirrors_the_beam_order(features):
    """Re-projecting an upside-down scan as if it were upright must miss the walls."""
    run = simulate(features, _cfg(15.0), seed=3)
    upright = dataclasses.replace(
        run, config=dataclasses.replace(run.config, lidar=LidarConfig(upside_down=False))
    )
    walls = _surfaces(run)
    i = len(run.scan_times) // 2
    right = shapely.distance(shapely.points(_reproject(run, i)), walls)
    wrong = shapely.distance(shapely.points(_reproject(upright, i)), walls)
    assert np.median(right) < 0.03 < np.median(wrong)


def test_trajectory_stays_in_free_space_and_is_drivable(loop_run):
    run, t = loop_run, loop_run.config.trajectory
    walls = run.world.lines()  # glass, clutter and partitions included: nothing to drive through
    track = shapely.LineString(run.truth[:, :2])
    assert track.distance(walls) >= t.robot_radius
    assert 85 < run.motion.length < 115 and run.motion.closed
    np.testing.assert_allclose(run.truth[-1, :2], run.truth[0, :2], atol=1e-6)  # a loop
    v = run.truth_twist[:, 0]
    assert v.max() <= t.speed + 1e-9 and v[0] == 0 and v[-1] == 0
    step_yaw = np.diff(run.truth[:, 2]) * t.rate
    assert np.abs(step_yaw).max() < 1.15 * t.max_yaw_rate
    assert np.abs(np.diff(v)).max() * t.rate < 1.2 * t.max_accel
    assert np.isclose(np.diff(run.truth[[0, -1], 2])[0], 2 * np.pi, atol=1e-6)  # ccw, one lap


def test_waypoint_loop_through_a_wall_is_refused(features):
    from bimloc.core.errors import BimlocError

    bad = TrajectoryConfig(waypoints=((1.5, 1.5), (28.5, 1.5), (15.0, 10.0)))
    with pytest.raises(BimlocError, match="waypoints"):
        simulate(features, SimConfig(trajectory=bad))


def test_start_pose_is_honoured(features):
    cfg = SimConfig(trajectory=TrajectoryConfig(length=20.0, start=(5.0, 18.6, np.pi)))
    run = simulate(features, cfg, seed=1)
    assert np.hypot(*(run.truth[0, :2] - (5.0, 18.6))) < 0.5  # the loop point nearest the start
    assert np.cos(run.truth[0, 2] - np.pi) > 0.95  # heading west along the north corridor


def test_odometry_without_errors_reproduces_truth(loop_run):
    zero = OdometryConfig(scale_error=0, yaw_scale_error=0, heading_bias=0, sigma_xy=0, sigma_yaw=0)
    odom, _ = simulate_odometry(loop_run.times, loop_run.truth, zero, np.random.default_rng(0))
    steps, dyaw = increments(loop_run.truth)
    np.testing.assert_allclose(odom, integrate(steps, dyaw), atol=1e-9)
    back = integrate(steps, dyaw, start=loop_run.truth[0])
    np.testing.assert_allclose(back, loop_run.truth, atol=1e-9)


@pytest.mark.parametrize("scale,bias", [(0.05, 0.0), (-0.03, 0.006), (0.0, -0.004)])
def test_odometry_drift_matches_its_configuration(loop_run, scale, bias):
    cfg = OdometryConfig(
        scale_error=scale, yaw_scale_error=0.0, heading_bias=bias, sigma_xy=0.01, sigma_yaw=0.002
    )
    odom, _ = simulate_odometry(loop_run.times, loop_run.truth, cfg, np.random.default_rng(5))
    true_len = np.hypot(*np.diff(loop_run.truth[:, :2], axis=0).T).sum()
    odo_len = np.hypot(*np.diff(odom[:, :2], axis=0).T).sum()
    est_scale = odo_len / true_len - 1
    assert abs(est_scale - scale) < 0.01  # noise adds a little length
    yaw_err = (odom[-1, 2] - odom[0, 2]) - (loop_run.truth[-1, 2] - loop_run.truth[0, 2])
    assert abs(yaw_err / true_len - bias) < 0.0015
    drift = np.hypot(*(odom[-1, :2] - odom[0, :2]))  # a closed loop ends where it started
    assert drift < 0.15 * true_len


def test_glass_is_invisible_and_blocks_nothing(features):
    run = simulate(features, _cfg(15.0, glass_ids=("I-E",)), seed=2)
    assert {"kind": "glass", "global_id": "I-E", "modelled_as_glass": False} in run.perturbations
    glass = run.world.segments[~run.world.visible]
    assert len(glass)
    glass_lines = shapely.multilinestrings(np.stack([glass[:, :2], glass[:, 2:]], axis=1))
    pts = np.vstack([_reproject(run, i) for i in range(0, len(run.scan_times), 5)])
    pts = shapely.points(pts)
    only_glass = (shapely.distance(pts, glass_lines) < 0.05) & (shapely.distance(pts, _surfaces(run)) > 0.05)
    assert only_glass.sum() == 0  # hits near the glass are on the walls joining it, not on it
    seen = simulate(features, _cfg(15.0, glass_invisible=False, glass_ids=("I-E",)), seed=2)
    pts2 = np.vstack([_reproject(seen, i) for i in range(0, len(seen.scan_times), 5)])
    assert (shapely.distance(shapely.points(pts2), glass_lines) < 0.05).sum() > 1000
    far = shapely.distance(pts, shapely.Point(2.8, 10.0)) < 6  # through the glass: the far side
    assert far.sum() > 1000


def test_displaced_and_missing_walls_are_applied_and_listed(features):
    cfg = _cfg(15.0, displaced=(Displacement("W-E", 0.25),), displaced_random=2, missing_random=1)
    run = simulate(features, cfg, seed=4)
    kinds = {}
    for p in run.perturbations:
        kinds.setdefault(p["kind"], []).append(p)
    gids = {f.global_id for f in features}
    assert len(kinds["displaced"]) == 3 and len(kinds["missing"]) == 1
    assert all(p["global_id"] in gids for k in ("displaced", "missing") for p in kinds[k])
    for p in kinds["displaced"]:
        assert 0.1 <= p["offset"] <= 0.5
        model = np.vstack([np.asarray(f.geometry.coords) for f in features if f.global_id == p["global_id"]])
        label = run.world.labels.index(p["global_id"])
        built = run.world.segments[run.world.owner == label][:, :2]
        # every built vertex is a model vertex moved by (dx, dy)
        moved = model + np.array([p["dx"], p["dy"]])
        gap = np.min(np.hypot(*(built[:, None] - moved[None]).transpose(2, 0, 1)), axis=1)
        assert gap.max() < 1e-9
    east = next(p for p in kinds["displaced"] if p["global_id"] == "W-E")
    assert np.isclose(abs(east["dx"]), 0.25) and east["dy"] == pytest.approx(0.0, abs=1e-12)
    assert kinds["missing"][0]["global_id"] not in run.world.labels
    # random picks are walls the robot sees; removals only inner ones (the building stays closed)
    from bimloc.sim.scenario import seen_walls

    inner, outer = seen_walls(features, cfg)
    # (the pilasters stand out of the outer walls' inner faces: seen, and inner)
    assert {"I-S", "I-E", "I-N", "I-W", "C-1", "C-2"} >= set(inner)
    assert {"W-S", "W-E", "W-N", "W-W"} >= set(outer)
    assert outer and kinds["missing"][0]["global_id"] in inner
    assert all(p["global_id"] in inner + outer for p in kinds["displaced"])


def test_people_and_clutter_are_seen_but_not_in_the_model(loop_run, features):
    model = shapely.union_all([f.geometry for f in features])
    pts = np.vstack([_reproject(loop_run, i) for i in range(0, len(loop_run.scan_times), 20)])
    off_model = shapely.distance(shapely.points(pts), model) > 0.15
    assert off_model.mean() > 0.005  # legs, boxes and partitions
    ids = [p["id"] for p in loop_run.perturbations if "id" in p]
    assert sum(i.startswith("person:") for i in ids) == 2
    assert sum(i.startswith("clutter:") for i in ids) == 5


def test_rep117_dropouts_and_range_limits(loop_run):
    lid, r = loop_run.config.lidar, loop_run.ranges
    assert r.dtype == np.float32 and r.shape[1] == lid.beams
    fin = r[np.isfinite(r)]
    assert fin.min() >= lid.range_min and fin.max() <= lid.range_max
    assert 0 < np.isnan(r).mean() < 3 * lid.nan_prob
    assert np.isposinf(r).mean() >= lid.dropout_prob * 0.8
    assert np.rad2deg(loop_run.angle_increment * lid.beams) == pytest.approx(lid.fov_deg)


def test_same_seed_same_run_and_parts_are_independent(features):
    a = simulate(features, _cfg(10.0), seed=11)
    b = simulate(features, _cfg(10.0), seed=11)
    c = simulate(features, _cfg(10.0), seed=12)
    d = simulate(features, _cfg(10.0, people=2), seed=11)
    np.testing.assert_array_equal(a.ranges, b.ranges)
    np.testing.assert_array_equal(a.odom, b.odom)
    assert not np.array_equal(a.odom, c.odom)
    np.testing.assert_array_equal(a.odom, d.odom)  # people do not change the odometry noise
