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

from bimloc.query.features import MapFeature
from bimloc.sim import people as P
from bimloc.sim import sensor
from bimloc.sim.config import SimConfig, validate
from bimloc.sim.odometry import simulate_odometry
from bimloc.sim.trajectory import Motion, footprint, plan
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
        x, y, th = self.scan_truth[i]
        c, s = np.cos(th), np.sin(th)
        return np.column_stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]])


def seen_walls(
    features: Sequence[MapFeature], cfg: SimConfig, min_hits: int = 200
) -> tuple[list[str], list[str]]:
    """GlobalIds of the modelled walls the robot's LiDAR sees along its planned loop: (inner,
    outer). Random displacements pick from both, removals from the inner ones only, so every
    perturbation is observable and a removal does not open the building."""
    model = build_world(
        features, replace(cfg.world, displaced_random=0, missing_random=0), np.random.default_rng(0)
    )
    motion = plan(model.lines(), cfg.trajectory)
    poses, _, _ = motion.sample(np.arange(0.0, motion.duration, 0.5))
    _, _, hit = sensor.true_ranges(poses, model.lidar_segments, np.zeros((len(poses), 0, 2)), 0.0, cfg.lidar)
    owner = model.owner[model.visible][hit[hit >= 0]]
    counts = np.bincount(owner, minlength=len(model.labels))
    outline = footprint(model.lines()).exterior
    seen = [(model.labels[i], i) for i in np.flatnonzero(counts >= min_hits)]
    segs = model.segments
    outer = {
        lab
        for lab, i in seen
        if shapely.distance(shapely.points(segs[model.owner == i][:, :2]), outline).min() < 0.05
    }
    return [lab for lab, _ in seen if lab not in outer], [lab for lab, _ in seen if lab in outer]


def simulate(
    features: Sequence[MapFeature], config: SimConfig | None = None, seed: int | None = None
) -> SimRun:
    """Simulate a run through the storey whose map is ``features`` (metres, storey frame).
    ``seed`` defaults to ``config.seed``; the same seed and config give the same run."""
    cfg = config or SimConfig()
    validate(cfg)
    seed = cfg.seed if seed is None else seed
    r_world, r_people, r_odom, r_lidar = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)
    )
    inner = outer = None
    if cfg.world.displaced_random or cfg.world.missing_random:
        inner, outer = seen_walls(features, cfg)
    world = build_world(features, cfg.world, r_world, inner, outer)
    motion = plan(world.lines(), cfg.trajectory)
    lanes, people = P.walkers(motion.path, world.lines(), cfg.world.people, cfg.world.people_speed, r_people)
    avoid = (
        shapely.union_all([lane.buffer(P.HIP + cfg.world.leg_radius + 0.15) for lane in lanes])
        if lanes
        else None
    )
    world = add_unmodelled(world, motion.path, cfg.trajectory.robot_radius + 0.25, cfg.world, r_world, avoid)

    duration = motion.duration + 1.0  # the robot also stands still for a second at the end
    rel = np.arange(0.0, duration, 1.0 / cfg.trajectory.rate)
    truth, v, w = motion.sample(rel)
    odom, odom_twist = simulate_odometry(rel, truth, cfg.odometry, r_odom)

    scan_rel = np.arange(0.0, duration, cfg.scan_period)
    scan_truth, _, _ = motion.sample(scan_rel)
    legs = P.legs(lanes, people, scan_rel)
    true_r, cosinc, _ = sensor.true_ranges(
        scan_truth, world.lidar_segments, legs, cfg.world.leg_radius, cfg.lidar
    )
    ranges = sensor.measure(true_r, cosinc, cfg.lidar, r_lidar)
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
    )
