"""The simulator's typed configuration: frozen dataclasses with the paper's defaults, loadable
from TOML (``[trajectory]``, ``[lidar]``, ``[odometry]``, ``[world]`` tables).

Defaults describe the paper's set-up (Hokuyo UTM-30LX mounted upside down close to the floor,
~100 m tele-operated loops, wheel odometry) so ``SimConfig()`` alone gives a realistic run.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bimloc.core import config
from bimloc.core.errors import BimlocError


@dataclass(frozen=True, slots=True)
class TrajectoryConfig:
    """A loop a wheeled robot could drive: wall-following at ``clearance`` from the walls, or a
    smoothed closed polyline through ``waypoints``; speed limited by curvature and acceleration."""

    length: float = 100.0  # metres; laps of the loop are repeated (or cut) to get close to it
    speed: float = 0.7  # m/s cruise
    max_yaw_rate: float = 0.6  # rad/s: slows the robot down in turns
    max_accel: float = 0.4  # m/s^2, tangential (start/stop) and lateral (v^2 kappa)
    robot_radius: float = 0.3  # m: the robot's footprint for free space
    clearance: float = 0.9  # m from wall surfaces to the path (reduced if the corridor is narrower)
    corner_radius: float = 0.6  # m: minimum turning radius of the planned loop
    start: tuple[float, ...] = ()  # (x, y) or (x, y, yaw): start near this point of the storey
    waypoints: tuple[tuple[float, float], ...] = ()  # closed loop through these instead
    direction: str = "ccw"  # "ccw" | "cw" round the wall-following loop
    rate: float = 50.0  # Hz: ground truth and odometry sample rate
    # "loop": the wall-following (or waypoint) loop; "route": an open drive through free space from
    # goal to goal (``waypoints`` in order, else random goals), stopping at each goal and turning
    # on the spot towards the next leg (an out-and-back at a dead end is a U-turn in place)
    mode: str = "loop"
    max_yaw_accel: float = 1.0  # rad/s^2: ramps the yaw rate of a turn on the spot
    uturns: int = 2  # random routes: at least this many goals where the robot turns back (> 150 deg)
    grid: float = 0.1  # m: cell of the free-space grid random routes are planned on


@dataclass(frozen=True, slots=True)
class LidarConfig:
    """Hokuyo UTM-30LX as in the paper. Beam ``i`` is at ``angle_min + i*increment`` in the
    laser frame; an upside-down mount (``roll = pi``) mirrors that in base_link (see sensor.py)."""

    rate: float = 40.0
    beams: int = 720
    fov_deg: float = 180.0
    range_min: float = 0.1
    range_max: float = 30.0
    noise_sigma: float = 0.015  # m, Gaussian on the true range
    noise_range: float = 0.0  # fraction of the range added to noise_sigma (far returns are worse)
    # s between consecutive beams (LaserScan.time_increment); 0 = an instantaneous scan. A
    # UTM-30LX turns once per 25 ms in 1,440 steps of 0.25 deg: 17.4 us
    time_increment: float = 0.0
    dropout_prob: float = 0.003  # per beam: no return, published as +inf (REP-117)
    nan_prob: float = 0.0005  # per beam: erroneous measurement, published as NaN (REP-117)
    grazing_deg: float = 82.0  # incidence beyond this returns nothing (+inf)
    # base_link -> laser, metres; z should match the map's section height (rules.ttl mountingHeight
    # 0.3 m): the simulated scan plane is that section, whatever z says
    mount_xyz: tuple[float, float, float] = (0.2, 0.0, 0.3)
    mount_yaw: float = 0.0  # rad
    upside_down: bool = True  # roll = pi, as in the paper
    frame_id: str = "laser"


@dataclass(frozen=True, slots=True)
class OdometryConfig:
    """Wheel odometry that drifts: a scale error on distance, a heading bias per metre driven
    and per second, and random walk noise. 3 % scale + 1 deg/m bias is a poorly calibrated robot."""

    scale_error: float = 0.03  # fraction: odometry distance = (1 + s) * true distance
    yaw_scale_error: float = 0.01  # fraction on rotation
    heading_bias: float = 0.004  # rad per metre driven (0.23 deg/m)
    yaw_rate_bias: float = 0.0  # rad/s (gyro-like bias, also while standing)
    sigma_xy: float = 0.01  # m per sqrt(m) driven
    sigma_yaw: float = 0.005  # rad per sqrt(m) driven
    # turning on the spot: the wheels slip, so the rotation is the worst part of wheel odometry
    sigma_yaw_turn: float = 0.0  # rad per sqrt(rad) turned
    turn_slip: float = 0.0  # m of false translation per rad turned (true translation is zero)
    # > 0: scale_error and heading_bias are scaled together so the odometry strays at most this
    # fraction of the whole distance from the truth (their signs and ratio kept)
    drift: float = 0.0


@dataclass(frozen=True, slots=True)
class Displacement:
    """One wall moved as built: ``offset`` metres along its face normal, or ``(dx, dy)``."""

    global_id: str
    offset: float = 0.0
    dx: float | None = None
    dy: float | None = None


@dataclass(frozen=True, slots=True)
class WorldConfig:
    """How the building as built differs from its model. Each item is seeded and switchable."""

    glass_invisible: bool = True  # IfcCurtainWall / isGlass walls let the beam through
    glass_ids: tuple[str, ...] = ()  # further walls (GlobalIds) that are glass in reality
    displaced: tuple[Displacement, ...] = ()
    displaced_random: int = 0  # how many further random walls to displace
    displaced_range: tuple[float, float] = (0.1, 0.5)  # metres, random offset magnitude
    # one side of a two-walled corridor moved (into it), the facing wall left where modelled
    displaced_corridor: int = 0
    corridor_range: tuple[float, float] = (0.25, 0.5)  # m: beyond a 0.25 m association gate
    # walls facing a displaced wall across free space that are glass as built (see through);
    # inner walls only, like removals: nothing is behind a facade to return a beam through it
    glass_opposite: int = 0
    missing_ids: tuple[str, ...] = ()  # walls modelled but not built
    # walls seen from the path that are dark or shiny: a beam hitting one returns nothing with
    # probability dark_dropout (where they stand, as modelled: no proof of free space)
    dark_walls: int = 0
    dark_dropout: float = 0.3
    missing_random: int = 0
    clutter: int = 0  # furniture boxes not in the model, beside the path
    clutter_size: tuple[float, float] = (0.3, 0.8)  # metres, box side range
    extra_partitions: int = 0  # thin walls built but not modelled
    partition_length: tuple[float, float] = (1.0, 2.5)
    people: int = 0  # people walking through the beam (two legs each)
    people_speed: float = 1.0  # m/s
    # "lane": everybody walks one offset copy of the robot's loop; "own": each person walks their
    # own route between random points of the free space, back and forth
    people_paths: str = "lane"
    leg_radius: float = 0.06
    max_cap: float = 0.6  # m: wall end caps closing a wall's two faces up to this thickness


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Everything the simulator needs besides the map and the seed."""

    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    start_time: float = 1_700_000_000.0  # unix seconds of the first message (reproducible bags)
    seed: int = 0  # used when simulate() / --seed give none

    @property
    def scan_period(self) -> float:
        return 1.0 / self.lidar.rate


def validate(cfg: SimConfig) -> None:
    """Reject values that would give a meaningless run, naming the key."""
    t, lid = cfg.trajectory, cfg.lidar
    checks = [
        (t.length > 0, "trajectory.length must be > 0"),
        (0 < t.speed <= 3.0, "trajectory.speed must be in (0, 3] m/s"),
        (t.max_yaw_rate > 0 and t.max_accel > 0, "trajectory.max_yaw_rate and max_accel must be > 0"),
        (t.rate > 0, "trajectory.rate must be > 0"),
        (t.direction in ("ccw", "cw"), "trajectory.direction must be 'ccw' or 'cw'"),
        (t.mode in ("loop", "route"), "trajectory.mode must be 'loop' or 'route'"),
        (
            t.max_yaw_accel > 0 and t.uturns >= 0 and t.grid > 0,
            "trajectory.max_yaw_accel, grid > 0, uturns >= 0",
        ),
        (
            cfg.world.people_paths in ("lane", "own"),
            "world.people_paths must be 'lane' or 'own'",
        ),
        (lid.noise_range >= 0, "lidar.noise_range must be >= 0"),
        (
            0 <= lid.time_increment * lid.beams <= 1.0 / lid.rate,
            "lidar.time_increment must be >= 0 and the sweep no longer than a scan period",
        ),
        (cfg.odometry.drift >= 0, "odometry.drift must be >= 0"),
        (0 <= cfg.world.dark_dropout <= 1, "world.dark_dropout must be in [0, 1]"),
        (len(t.start) in (0, 2, 3), "trajectory.start must be [x, y] or [x, y, yaw]"),
        (
            len(t.waypoints) == 0 or len(t.waypoints) >= (2 if t.mode == "route" else 3),
            "trajectory.waypoints needs at least 3 points (2 for a route)",
        ),
        (lid.beams >= 2 and 0 < lid.fov_deg <= 360, "lidar.beams >= 2 and 0 < lidar.fov_deg <= 360"),
        (0 <= lid.range_min < lid.range_max, "lidar.range_min must be below lidar.range_max"),
        (lid.rate > 0 and lid.noise_sigma >= 0, "lidar.rate > 0 and lidar.noise_sigma >= 0"),
        (0 <= lid.dropout_prob + lid.nan_prob < 1, "lidar dropout/nan probabilities must be in [0, 1)"),
        (0 < lid.grazing_deg <= 90, "lidar.grazing_deg must be in (0, 90]"),
        (math.isfinite(cfg.start_time) and cfg.start_time >= 0, "start_time must be >= 0"),
    ]
    for ok, msg in checks:
        if not ok:
            raise BimlocError(msg)


def load_config(path: str | Path | None = None) -> SimConfig:
    """The defaults, overridden by ``[sim]`` of ``bimloc.toml`` and by a scenario file at
    ``path`` (see examples/scenario.toml and :mod:`bimloc.core.config`), then checked."""
    cfg = config.load(SimConfig, "sim", path)
    try:
        validate(cfg)
    except BimlocError as exc:
        raise BimlocError(f"bad simulator config: {exc}", path or config.root_file()) from None
    return cfg


def to_dict(cfg: SimConfig) -> dict[str, Any]:
    """JSON-ready form (tuples as lists) for the companion file."""
    return dataclasses.asdict(cfg)
