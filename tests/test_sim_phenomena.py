"""What real drives do that the simulator now models, each checked against its own definition:
turns on the spot, one side of a corridor displaced, glass opposite a displaced wall, walls
displaced through other elements refused, dropouts at their rate, turn slip in the odometry,
people on their own routes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely

from bimloc.core.errors import BimlocError
from bimloc.sim import SimConfig, sensor, simulate
from bimloc.sim import people as sim_people
from bimloc.sim.config import (
    Displacement,
    LidarConfig,
    OdometryConfig,
    TrajectoryConfig,
    WorldConfig,
)
from bimloc.sim.odometry import increments
from bimloc.sim.synthetic import corridor_and_rooms, ring_corridor

FAST_LIDAR = LidarConfig(rate=10.0, beams=360)
SHARP_LIDAR = LidarConfig(rate=10.0, beams=360, noise_sigma=0.002, dropout_prob=0.0, nan_prob=0.0)


@pytest.fixture(scope="module")
def rooms():
    return corridor_and_rooms()


@pytest.fixture(scope="module")
def uturn_run(rooms):
    """Down the corridor to its east end, a U-turn on the spot, back west."""
    cfg = SimConfig(
        trajectory=TrajectoryConfig(mode="route", waypoints=((2.0, 1.1), (18.0, 1.1), (4.0, 1.1))),
        odometry=OdometryConfig(yaw_scale_error=0.02, sigma_yaw_turn=0.0, turn_slip=0.03, sigma_yaw=0.0),
        lidar=FAST_LIDAR,
    )
    return simulate(rooms, cfg, seed=1)


def _turn_window(run) -> tuple[np.ndarray, float]:
    ((start, end, angle),) = run.motion.turns
    rel = run.times - run.times[0]
    return (rel >= start) & (rel <= end), angle


def test_a_turn_on_the_spot_has_no_translation_and_the_truth_shows_it(uturn_run):
    inside, angle = _turn_window(uturn_run)
    assert abs(abs(angle) - np.pi) < 0.05
    xy = uturn_run.truth[inside, :2]
    assert inside.sum() > 100 and np.ptp(xy, axis=0).max() < 1e-9
    yaw = uturn_run.truth[inside, 2]
    assert abs(abs(yaw[-1] - yaw[0]) - np.pi) < 0.05
    assert np.all(uturn_run.truth_twist[inside, 0] == 0.0)
    rate = np.abs(np.diff(yaw) / np.diff(uturn_run.times[inside]))
    assert rate.max() <= uturn_run.config.trajectory.max_yaw_rate * 1.02


def test_odometry_gets_the_turn_wrong_by_its_rotation_scale_and_slips(uturn_run):
    inside, _ = _turn_window(uturn_run)
    i = np.flatnonzero(inside)
    true = uturn_run.truth[i[-1], 2] - uturn_run.truth[i[0], 2]
    odo = uturn_run.odom[i[-1], 2] - uturn_run.odom[i[0], 2]
    assert odo / true == pytest.approx(1.02, abs=1e-3)
    steps, _ = increments(uturn_run.odom[i])
    slip = np.hypot(*steps.sum(axis=0))
    assert slip == pytest.approx(0.03 * abs(true), rel=0.02)


def test_a_route_drives_through_doors_and_keeps_off_the_walls(rooms):
    cfg = SimConfig(trajectory=TrajectoryConfig(mode="route", length=40.0), lidar=FAST_LIDAR)
    run = simulate(rooms, cfg, seed=5)
    track = shapely.LineString(run.truth[:, :2])
    assert run.motion.length >= 40.0
    assert track.distance(run.world.lines()) >= cfg.trajectory.robot_radius
    in_rooms = run.truth[:, 1] > 2.5
    assert in_rooms.any() and (~in_rooms).any()  # through a door between corridor and a room
    assert sum(abs(a) > np.deg2rad(150) for _, _, a in run.motion.turns) >= cfg.trajectory.uturns


def _scan_points(run, step: int = 5) -> np.ndarray:
    return np.vstack([run.scan_points(i) for i in range(0, len(run.scan_times), step)])


def _faces(features, gid: str) -> shapely.MultiLineString:
    return shapely.union_all([f.geometry for f in features if f.global_id == gid and f.kind == "wall_face"])


def test_one_side_of_a_corridor_moves_its_returns_by_the_displacement(rooms):
    cfg = SimConfig(
        trajectory=TrajectoryConfig(mode="route", waypoints=((2.0, 1.1), (18.0, 1.1))),
        world=WorldConfig(displaced_corridor=1, corridor_range=(0.3, 0.5)),
        lidar=SHARP_LIDAR,
    )
    run = simulate(rooms, cfg, seed=2)
    (moved,) = [p for p in run.perturbations if p["kind"] == "displaced"]
    other = moved["corridor_opposite"]
    assert 0.3 <= moved["offset"] <= 0.5 and other not in {p.get("global_id") for p in run.perturbations}
    pts = shapely.points(_scan_points(run))
    vec = np.array([moved["dx"], moved["dy"]])
    model = _faces(rooms, moved["global_id"])
    built = shapely.affinity.translate(model, *vec)
    on_built = shapely.distance(pts, built) < 0.01
    assert on_built.sum() > 500
    # those returns stand off the modelled faces by the displacement, the facing wall's do not
    off = shapely.distance(pts[on_built], model)
    assert np.median(off) == pytest.approx(moved["offset"], abs=0.01)
    assert (shapely.distance(pts, _faces(rooms, other)) < 0.01).sum() > 500
    # into the corridor: towards the wall facing it
    towards = shapely.distance(built, _faces(rooms, other)) < shapely.distance(model, _faces(rooms, other))
    assert towards


def test_a_glass_wall_stands_opposite_a_displaced_wall_and_returns_nothing(rooms):
    cfg = SimConfig(
        trajectory=TrajectoryConfig(mode="route", waypoints=((2.0, 1.1), (18.0, 1.1))),
        world=WorldConfig(glass_opposite=1),
        lidar=SHARP_LIDAR,
    )
    run = simulate(rooms, cfg, seed=3)
    (glass,) = [p for p in run.perturbations if p["kind"] == "glass"]
    displaced = {p["global_id"]: p for p in run.perturbations if p["kind"] == "displaced"}
    assert displaced[glass["opposite_of"]]["opposite_glass"] == glass["global_id"]
    pts = shapely.points(_scan_points(run))
    seen = run.world.lidar_segments
    solid = shapely.multilinestrings(np.stack([seen[:, :2], seen[:, 2:]], axis=1))
    on_glass = shapely.distance(pts, _faces(rooms, glass["global_id"])) < 0.03
    assert not (on_glass & (shapely.distance(pts, solid) > 0.03)).any()  # (corners: the walls it meets)


@pytest.mark.parametrize(
    ("gid", "offset", "through"),
    [("W-S", 0.3, "C-1"), ("I-S", -2.75, "W-S"), ("W-E", -0.4, None)],
)
def test_a_wall_displaced_through_another_element_is_refused(gid, offset, through):
    """W-S inwards meets its pilaster C-1; I-S across the corridor meets the outer wall; W-E
    outwards meets nothing."""
    cfg = SimConfig(
        trajectory=TrajectoryConfig(length=10.0), world=WorldConfig(displaced=(Displacement(gid, offset),))
    )
    if through is None:
        simulate(ring_corridor(), cfg, seed=0)
        return
    with pytest.raises(BimlocError) as exc:
        simulate(ring_corridor(), cfg, seed=0)
    msg = str(exc.value)
    assert "\n" not in msg and gid in msg and through in msg


def test_random_displacements_never_pass_through_an_element():
    """All eight ring walls moved at random: the outer walls with pilasters only outwards."""
    from bimloc.sim.world import build_world

    cfg = WorldConfig(displaced_random=8, displaced_range=(0.3, 0.5))
    for seed in range(10):
        world = build_world(ring_corridor(), cfg, np.random.default_rng(seed))
        moved = {p["global_id"]: p for p in world.perturbations if p["kind"] == "displaced"}
        assert len(moved) == 8
        assert moved["W-S"]["dy"] < 0 < moved["W-N"]["dy"]


def test_dropouts_are_inf_and_nan_at_the_stated_rates():
    rng = np.random.default_rng(0)
    true_r = np.full((400, 720), 5.0)
    cfg = LidarConfig(dropout_prob=0.01, nan_prob=0.002, noise_sigma=0.0)
    r = sensor.measure(true_r, np.ones_like(true_r), cfg, rng)
    n = true_r.size
    for frac, rate in ((np.isposinf(r).mean(), 0.01), (np.isnan(r).mean(), 0.002)):
        assert abs(frac - rate) < 4 * np.sqrt(rate * (1 - rate) / n)
    assert np.all(r[np.isfinite(r)] == 5.0)


def test_range_noise_grows_with_the_range():
    rng = np.random.default_rng(1)
    cfg = LidarConfig(noise_sigma=0.01, noise_range=0.001, dropout_prob=0.0, nan_prob=0.0)
    for rng_m in (2.0, 20.0):
        true_r = np.full((200, 720), rng_m)
        err = sensor.measure(true_r, np.ones_like(true_r), cfg, rng).astype(float) - rng_m
        assert np.std(err) == pytest.approx(0.01 + 0.001 * rng_m, rel=0.05)


def test_people_walk_their_own_routes_in_free_space(rooms):
    cfg = SimConfig(
        trajectory=TrajectoryConfig(mode="route", waypoints=((2.0, 1.1), (18.0, 1.1))),
        world=WorldConfig(people=3, people_paths="own"),
        lidar=FAST_LIDAR,
    )
    run = simulate(rooms, cfg, seed=4)
    people = [p for p in run.perturbations if p["kind"] == "person"]
    assert len(people) == 3
    routes = {tuple(map(tuple, np.round(p["route"], 1))) for p in people}
    assert len(routes) == 3  # not one shared lane
    times = run.scan_times - run.times[0]
    feet = sim_people.legs(run.walkers, people, times)
    assert (
        shapely.distance(shapely.points(feet.reshape(-1, 2)), run.world.lines()).min()
        >= run.config.world.leg_radius
    )
    # nor through the robot (it does not dodge them: they are timed to miss it)
    gap = np.hypot(*(feet - run.scan_truth[:, None, :2]).transpose(2, 0, 1)).min()
    assert gap >= cfg.trajectory.robot_radius + cfg.world.leg_radius
    assert all(w.length > 3.0 for w in run.walkers)


def test_a_dark_wall_swallows_its_share_of_the_beams_and_stays_where_modelled(rooms):
    cfg = SimConfig(
        trajectory=TrajectoryConfig(mode="route", waypoints=((2.0, 1.1), (18.0, 1.1))),
        world=WorldConfig(dark_walls=1, dark_dropout=0.4),
        lidar=LidarConfig(rate=10.0, beams=360, dropout_prob=0.0, nan_prob=0.0),
    )
    run = simulate(rooms, cfg, seed=6)
    (dark,) = [p for p in run.perturbations if p["kind"] == "dark"]
    assert not [p for p in run.perturbations if p["kind"] in ("displaced", "missing", "glass")]
    # the beams that would hit it: cast again without noise or dropouts
    from bimloc.sim.sensor import true_ranges

    _, _, hit = true_ranges(
        run.scan_truth, run.world.lidar_segments, np.zeros((len(run.scan_truth), 0, 2)), 0.0, cfg.lidar
    )
    owner = np.where(hit >= 0, run.world.owner[run.world.visible][np.maximum(hit, 0)], -1)
    on_dark = owner == run.world.labels.index(dark["global_id"])
    lost = ~np.isfinite(run.ranges)
    assert on_dark.sum() > 5000
    assert lost[on_dark].mean() == pytest.approx(0.4, abs=0.03)
    assert lost[(owner >= 0) & ~on_dark].mean() < 0.02  # (grazing beams only)


def test_a_scan_swept_while_turning_on_the_spot_is_sheared(rooms):
    """Beams measured later in the sweep come from a turned robot: reprojected from the sweep's
    own poses they lie on the walls, from the stamp's pose alone the last ones do not."""
    lid = LidarConfig(
        rate=20.0, beams=360, noise_sigma=0.0, dropout_prob=0.0, nan_prob=0.0, time_increment=1 / 20 / 360
    )
    cfg = SimConfig(
        trajectory=TrajectoryConfig(mode="route", waypoints=((2.0, 1.1), (18.0, 1.1), (4.0, 1.1))), lidar=lid
    )
    run = simulate(rooms, cfg, seed=1)
    ((start, end, _),) = run.motion.turns
    rel = run.scan_times - run.times[0]
    i = int(np.flatnonzero((rel > start + 2.0) & (rel < end - 2.0))[0])  # turning at full rate
    seen = run.world.lidar_segments
    walls = shapely.multilinestrings(np.stack([seen[:, :2], seen[:, 2:]], axis=1))
    swept = shapely.distance(shapely.points(run.scan_points(i)), walls)
    assert swept.max() < 1e-6
    driving = int(np.flatnonzero(rel > 10.0)[0])  # straight down the corridor: fewer parts, exact
    assert shapely.distance(shapely.points(run.scan_points(driving)), walls).max() < 1e-6
    flat = dataclasses.replace(run, sweep=None)  # every beam from the stamp's pose
    d = shapely.distance(shapely.points(flat.scan_points(i)), walls)
    assert np.percentile(d, 90) > 0.005  # sheared: 0.6 rad/s x 50 ms is 3 cm at 1 m
