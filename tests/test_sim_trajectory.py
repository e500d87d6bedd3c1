"""Unit tests of sim/trajectory.py, sim/route.py and sim/freespace.py: free space, loops, routes,
speed profiles and turns on the spot."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point

from bimloc.core.errors import BimlocError
from bimloc.sim.config import TrajectoryConfig, WorldConfig
from bimloc.sim.freespace import free_grid, resample, smooth_path, trace
from bimloc.sim.route import turn_table
from bimloc.sim.synthetic import corridor_and_rooms, ring_corridor
from bimloc.sim.trajectory import PAUSE, _profile, footprint, free_region, plan, waypoint_loop
from bimloc.sim.world import build_world


@pytest.fixture(scope="module")
def ring():
    return build_world(ring_corridor(), WorldConfig(), np.random.default_rng(0)).lines()


@pytest.fixture(scope="module")
def rooms():
    return build_world(corridor_and_rooms(), WorldConfig(), np.random.default_rng(0)).lines()


def test_footprint_closes_a_doorway_in_the_outline():
    # a 10 x 6 box with a 1 m opening in its south side
    walls = shapely.MultiLineString(
        [[(0, 0), (4.5, 0)], [(5.5, 0), (10, 0)], [(10, 0), (10, 6), (0, 6), (0, 0)]]
    )
    assert footprint(walls, 1.6).area == pytest.approx(60.0, rel=0.02)
    assert footprint(walls, None).area == pytest.approx(60.0)


def test_free_region_keeps_the_robot_radius_and_refuses_a_start_in_a_wall(ring):
    region = free_region(ring, 0.3, Point(15.0, 1.4))
    assert region.contains(Point(15.0, 1.4)) and not region.contains(Point(15.0, 10.0))  # inner block
    assert region.distance(ring) == pytest.approx(0.3, abs=0.01)
    with pytest.raises(BimlocError, match="not in free space"):
        free_region(ring, 0.3, Point(15.0, 0.0))


def test_the_speed_profile_respects_speed_yaw_rate_and_acceleration():
    cfg = TrajectoryConfig(speed=0.8, max_yaw_rate=0.5, max_accel=0.3)
    s = np.linspace(0.0, 20.0, 401)
    kappa = np.where((s > 8) & (s < 12), 1.0, 0.0)  # a 1 m radius bend in the middle
    v, t = _profile(s, kappa, cfg)
    assert v[0] == v[-1] == 0.0 and v.max() == pytest.approx(0.8)
    assert np.all(v[(s > 8) & (s < 12)] <= 0.5 + 1e-12)  # yaw rate v * kappa
    assert np.all(np.diff(v**2) <= 2 * cfg.max_accel * np.diff(s) + 1e-12)
    assert np.all(np.diff(t) > 0)


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_the_wall_following_loop_is_closed_clear_and_turns_the_asked_way(ring, direction):
    cfg = TrajectoryConfig(length=90.0, direction=direction)
    m = plan(ring, cfg)
    assert m.closed and m.laps == 1 and 80 < m.length < 100
    assert LineString(m.xy).distance(ring) >= cfg.robot_radius
    assert shapely.Polygon(m.xy).exterior.is_ccw == (direction == "ccw")
    assert m.turns == ()


def test_motion_sample_stands_still_in_the_pauses(ring):
    m = plan(ring, TrajectoryConfig(length=30.0))
    poses, v, w = m.sample(np.array([0.0, PAUSE * 0.5, m.duration]))
    assert np.allclose(poses[0], poses[1]) and v[0] == v[1] == 0.0 and w[0] == 0.0
    assert np.allclose(poses[2, :2], m.xy[-1])


def test_a_waypoint_loop_through_a_wall_is_refused(ring):
    with pytest.raises(BimlocError, match=r"passes .* from a wall"):
        waypoint_loop(np.array([[1.4, 1.4], [28.6, 1.4], [15.0, 10.0]]), ring, TrajectoryConfig())


@pytest.mark.parametrize("dyaw", [np.pi, -np.pi / 2, 0.2])
def test_a_turn_on_the_spot_ramps_its_yaw_rate(dyaw):
    cfg = TrajectoryConfig(max_yaw_rate=0.6, max_yaw_accel=1.0)
    t, yaw = turn_table(dyaw, cfg)
    assert yaw[0] == 0.0 and yaw[-1] == pytest.approx(dyaw)
    rate = np.diff(yaw) / np.diff(t)
    assert np.all(np.abs(rate) <= 0.6 + 1e-9) and np.all(np.sign(rate[np.abs(rate) > 1e-9]) == np.sign(dyaw))
    assert np.abs(np.diff(rate) / np.diff(t)[1:]).max() <= 1.0 * 1.05


def test_the_grid_path_between_rooms_goes_through_the_doors(rooms):
    region = free_region(rooms, 0.35, Point(2.0, 1.1))
    grid = free_grid(region, 0.1)
    a, b = grid.cell((2.5, 6.0)), grid.cell((17.5, 6.0))  # the two rooms, R-1 between them
    _, pred = grid.distances(a)
    pts = grid.centre(trace(pred, a, b))
    assert len(pts) > 2 and pts[:, 1].min() < 2.0  # down into the corridor and back up
    assert np.all(shapely.contains_xy(region.buffer(0.08), pts[:, 0], pts[:, 1]))
    smooth = smooth_path(pts, rooms, 0.37, 1.0)
    assert LineString(smooth).distance(rooms) >= 0.37
    assert np.allclose(smooth[[0, -1]], pts[[0, -1]])


def test_resample_keeps_the_ends_and_the_step():
    pts = resample(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), 0.1)
    assert np.allclose(pts[[0, -1]], [[0, 0], [1, 1]])
    assert np.allclose(np.hypot(*np.diff(pts, axis=0).T), 0.1, atol=1e-9)


def test_a_random_route_is_long_enough_and_turns_back_in_place(rooms):
    cfg = TrajectoryConfig(mode="route", length=50.0, uturns=2)
    m = plan(rooms, cfg, np.random.default_rng(7))
    assert m.length >= 50.0 and not m.closed and len(m.goals) >= 3
    assert sum(abs(a) > np.deg2rad(150) for _, _, a in m.turns) >= 2
    assert LineString(m.xy).distance(rooms) >= cfg.robot_radius
    assert np.all(np.diff(m.t) > 0)
    again = plan(rooms, cfg, np.random.default_rng(7))
    assert np.array_equal(again.xy, m.xy)  # seeded
    replay = plan(rooms, cfg, None, goals=m.goals)
    assert np.allclose(replay.xy, m.xy)  # the same goals give the same drive
