"""``simulate(features, config, seed) -> SimRun``: the whole run in memory, no store, no files.

Each random part (world, people, odometry, LiDAR noise) draws from its own child of the seed,
so switching people on does not change the odometry noise of the same seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point

from bimloc.query.features import MapFeature
from bimloc.sim import people as pedestrians
from bimloc.sim import sensor
from bimloc.sim.config import SimConfig, validate
from bimloc.sim.freespace import free_grid
from bimloc.sim.odometry import simulate_odometry
from bimloc.sim.route import UnreachableError
from bimloc.sim.trajectory import DOORS, Motion, footprint, free_region, plan
from bimloc.sim.world import World, add_unmodelled, build_world


@dataclass(frozen=True)
class SimRun:
    """A simulated run. Times are unix seconds; poses are ``(x, y, yaw)`` with yaw unwrapped.

    ``truth`` is base_link in the storey frame (``map``) at ``times``; ``odom`` is base_link in
    the ``odom`` frame (starts at the origin) at the same times; ``scan_truth`` is base_link at
    ``scan_times``; ``ranges[i, j]`` is beam ``j`` of scan ``i`` at laser-frame angle
    ``angle_min + j * angle_increment`` (see :mod:`bimloc.sim.sensor` for the mount)."""

    config: SimConfig
    seed: int
    times: np.ndarray
    truth: np.ndarray
    odom: np.ndarray
    odom_twist: np.ndarray  # (n, 2) measured forward speed and yaw rate
    truth_twist: np.ndarray  # (n, 2)
    scan_times: np.ndarray
    scan_truth: np.ndarray
    ranges: np.ndarray  # float32 (scans, beams)
    angle_min: float
    angle_increment: float
    world: World
    motion: Motion
    people: list[dict[str, Any]] = field(default_factory=list)
    walkers: list = field(default_factory=list)  # each person's path (LineString), as ``people``
    # (scans, chunks, 3): base_link at each part of a swept scan (sensor.sweep_chunks)
    sweep: np.ndarray | None = None

    @property
    def perturbations(self) -> list[dict[str, Any]]:
        """What differs from the model (by GlobalId where it is a model element)."""
        return [*self.world.perturbations, *self.people]

    @property
    def laser_angles(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(self.ranges.shape[1])

    def scan_points(self, i: int, frame: str = "map") -> np.ndarray:
        """Finite returns of scan ``i`` as ``(n, 2)`` points in ``base_link`` or ``map``."""
        lid = self.config.lidar
        r = self.ranges[i].astype(float)
        ok = np.isfinite(r)
        a = sensor.base_angles(lid)[ok]
        pts = np.column_stack([r[ok] * np.cos(a), r[ok] * np.sin(a)]) + lid.mount_xyz[:2]
        if frame == "base_link":
            return pts
        if self.sweep is None:  # one pose for the whole scan
            x, y, th = self.scan_truth[i]
        else:  # each beam from where the robot was when it was measured
            chunks = sensor.sweep_chunks(lid)
            at = np.concatenate([np.full(b.stop - b.start, k) for k, (b, _) in enumerate(chunks)])[ok]
            x, y, th = self.sweep[i][at].T
        c, s = np.cos(th), np.sin(th)
        return np.column_stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]])


REDRAWS = 5  # times the random as-built changes are drawn again when they block the route


def model_world(features: Sequence[MapFeature], cfg: SimConfig) -> World:
    """The world with only the named (not the random) as-built changes."""
    quiet = replace(
        cfg.world, displaced_random=0, missing_random=0, displaced_corridor=0, glass_opposite=0, dark_walls=0
    )
    return build_world(features, quiet, np.random.default_rng(0))


def seen_walls(
    features: Sequence[MapFeature],
    cfg: SimConfig,
    min_hits: int = 200,
    model: World | None = None,
    motion: Motion | None = None,
) -> tuple[list[str], list[str]]:
    """GlobalIds of the modelled walls the robot's LiDAR sees along its planned loop: (inner,
    outer). Random displacements pick from both, removals from the inner ones only, so every
    perturbation is observable and a removal does not open the building. ``model`` and
    ``motion``: the model world and the motion planned in it, if already at hand."""
    model = model or model_world(features, cfg)
    motion = motion or plan(model.lines(), cfg.trajectory)
    poses, _, _ = motion.sample(np.arange(0.0, motion.duration, 0.5))
    _, _, hit = sensor.true_ranges(poses, model.lidar_segments, np.zeros((len(poses), 0, 2)), 0.0, cfg.lidar)
    owner = model.owner[model.visible][hit[hit >= 0]]
    counts = np.bincount(owner, minlength=len(model.labels))
    # the outline closed over the widest door that still keeps it inside the building: a
    # narrow closing leaves a facade with wide openings partly outside the outline
    outline = max((footprint(model.lines(), d) for d in DOORS), key=lambda g: g.area).boundary
    seen = [(model.labels[i], i) for i in np.flatnonzero(counts >= min_hits)]
    segs = model.segments
    outer = {
        lab
        for lab, i in seen
        if shapely.distance(shapely.points(segs[model.owner == i][:, :2]), outline).min() < 0.05
    }
    return [lab for lab, _ in seen if lab not in outer], [lab for lab, _ in seen if lab in outer]


def _people_and_clutter(
    world: World, motion: Motion, cfg: SimConfig, r_world: np.random.Generator, r_people: np.random.Generator
) -> tuple[World, list, list[dict[str, Any]]]:
    """Clutter beside the path and people: on one lane (clutter kept off it), or on their own
    routes (planned after the clutter, round it)."""
    w, clear = cfg.world, cfg.trajectory.robot_radius + 0.25
    if w.people_paths == "own":
        world = add_unmodelled(world, motion.path, clear, w, r_world)
        region = free_region(world.lines(), pedestrians.HIP + w.leg_radius + 0.05, Point(motion.xy[0]))
        scan_rel = np.arange(0.0, motion.duration + 1.0, cfg.scan_period)  # as simulate's
        robot = motion.sample(scan_rel)[0][:, :2]
        clears = pedestrians.clear_of(scan_rel, robot, cfg.trajectory.robot_radius + w.leg_radius + 0.05)
        lanes, people = pedestrians.own_routes(
            free_grid(region, 0.1), w.people, w.people_speed, r_people, clears
        )
        return world, lanes, people
    lanes, people = pedestrians.walkers(motion.path, world.lines(), w.people, w.people_speed, r_people)
    avoid = (
        shapely.union_all([lane.buffer(pedestrians.HIP + w.leg_radius + 0.15) for lane in lanes])
        if lanes
        else None
    )
    return add_unmodelled(world, motion.path, clear, w, r_world, avoid), lanes, people


def simulate(
    features: Sequence[MapFeature], config: SimConfig | None = None, seed: int | None = None
) -> SimRun:
    """Simulate a run through the storey whose map is ``features`` (metres, storey frame).
    ``seed`` defaults to ``config.seed``; the same seed and config give the same run."""
    cfg = config or SimConfig()
    validate(cfg)
    seed = cfg.seed if seed is None else seed
    r_world, r_people, r_odom, r_lidar, r_route = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)
    )
    inner = outer = None
    goals: tuple[tuple[float, float], ...] = ()
    w = cfg.world
    if w.displaced_random or w.missing_random or w.displaced_corridor or w.glass_opposite or w.dark_walls:
        # the route is drawn in the model; the random changes are picked among the walls it sees,
        # then the same goals are driven to in the building as built
        model = model_world(features, cfg)
        motion = plan(model.lines(), cfg.trajectory, r_route)
        goals = motion.goals
        inner, outer = seen_walls(features, cfg, model=model, motion=motion)
    for attempt in range(REDRAWS + 1):
        world = build_world(features, cfg.world, r_world, inner, outer)
        try:
            motion = plan(world.lines(), cfg.trajectory, r_route, goals)
            break
        except UnreachableError:  # a moved wall narrowed a door the route needs: draw the changes again
            if not goals or attempt == REDRAWS:
                raise
    world, lanes, people = _people_and_clutter(world, motion, cfg, r_world, r_people)

    duration = motion.duration + 1.0  # the robot also stands still for a second at the end
    rel = np.arange(0.0, duration, 1.0 / cfg.trajectory.rate)
    truth, v, w = motion.sample(rel)
    odom, odom_twist = simulate_odometry(rel, truth, cfg.odometry, r_odom)

    scan_rel = np.arange(0.0, duration, cfg.scan_period)
    scan_truth, _, _ = motion.sample(scan_rel)
    legs = pedestrians.legs(lanes, people, scan_rel)
    true_r, cosinc, hit, sweep = sensor.swept_ranges(
        motion.sample, scan_rel, world.lidar_segments, legs, cfg.world.leg_radius, cfg.lidar
    )
    dark = None
    if world.dropout is not None:
        dark = np.where(hit >= 0, world.lidar_dropout[np.maximum(hit, 0)], 0.0)
    ranges = sensor.measure(true_r, cosinc, cfg.lidar, r_lidar, dark)
    t0 = cfg.start_time
    return SimRun(
        config=cfg,
        seed=seed,
        times=t0 + rel,
        truth=truth,
        odom=odom,
        odom_twist=odom_twist,
        truth_twist=np.column_stack([v, w]),
        scan_times=t0 + scan_rel,
        scan_truth=scan_truth,
        ranges=ranges,
        angle_min=sensor.angle_min(cfg.lidar),
        angle_increment=sensor.increment(cfg.lidar),
        world=world,
        motion=motion,
        people=people,
        walkers=lanes,
        sweep=sweep if sweep.shape[1] > 1 else None,
    )
