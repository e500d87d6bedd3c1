"""The 2D LiDAR: beam geometry, the base_link -> laser mount, and range noise per REP-117.

Convention (the one ROS tools assume, so tf does the mirroring):
- ``ranges[i]`` is measured at ``theta_i = angle_min + i * angle_increment`` in the **laser
  frame**, counter-clockwise about the laser's own z axis; the fan is symmetric about x.
- The mount is ``base_link -> laser`` = translation ``mount_xyz`` and rotation
  ``Rz(mount_yaw) * Rx(roll)``, with ``roll = pi`` for the paper's upside-down scanner. Upside
  down, the laser's z axis points at the floor, so a beam at ``theta_i`` in the laser frame points
  at ``mount_yaw - theta_i`` in base_link: the beam order is mirrored (index 0 is on the robot's
  left instead of its right). Re-project with the tf, never by assuming ``+theta``.
- No return within range is ``+inf``, an erroneous reading ``NaN``, closer than ``range_min``
  ``-inf`` (REP-117). Scans are instantaneous (``time_increment = 0``, the default) or swept:
  beam ``i`` is measured ``i * time_increment`` after the stamp, from where the robot is then,
  so a scan taken while turning is sheared (the motion distortion a real spinning scanner has;
  :func:`sweep_chunks` approximates the sweep by ``SWEEP_CHUNKS`` instants per scan).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from bimloc.core.raycast import cast_circles, cast_segments
from bimloc.sim.config import LidarConfig


def increment(cfg: LidarConfig) -> float:
    """Angle between beams (rad)."""
    return float(np.deg2rad(cfg.fov_deg) / cfg.beams)


def angle_min(cfg: LidarConfig) -> float:
    """Bearing of the first beam (rad, laser frame): the field of view centred on the laser's x axis."""
    return -0.5 * (cfg.beams - 1) * increment(cfg)


def laser_angles(cfg: LidarConfig) -> np.ndarray:
    """``theta_i`` of each beam in the laser frame (what LaserScan's angle fields describe)."""
    return angle_min(cfg) + increment(cfg) * np.arange(cfg.beams)


def mirror(cfg: LidarConfig) -> float:
    """-1 for an upside-down mount (beam angles negate in base_link), +1 otherwise."""
    return -1.0 if cfg.upside_down else 1.0


def base_angles(cfg: LidarConfig) -> np.ndarray:
    """Direction of beam ``i`` in base_link (radians), for the same indices as ``ranges``."""
    return cfg.mount_yaw + mirror(cfg) * laser_angles(cfg)


def mount_rpy(cfg: LidarConfig) -> tuple[float, float, float]:
    """The laser's roll, pitch, yaw on the robot (rad): upside down is a roll of pi."""
    return (np.pi if cfg.upside_down else 0.0, 0.0, cfg.mount_yaw)


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) for ROS fixed-axis roll-pitch-yaw (R = Rz Ry Rx)."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return (
        float(sr * cp * cy - cr * sp * sy),
        float(cr * sp * cy + sr * cp * sy),
        float(cr * cp * sy - sr * sp * cy),
        float(cr * cp * cy + sr * sp * sy),
    )


def laser_origins(poses: np.ndarray, cfg: LidarConfig) -> tuple[np.ndarray, np.ndarray]:
    """World position of the laser and the heading its beam fan is measured from, per pose."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    mx, my = cfg.mount_xyz[0], cfg.mount_xyz[1]
    xy = poses[:, :2] + np.column_stack([c * mx - s * my, s * mx + c * my])
    return xy, poses[:, 2]


SWEEP_CHUNKS = 8  # instants a swept scan is cast from (the shear within one is 1/8 of the sweep's)
STRAIGHT_CHUNKS = 2  # for scans taken while hardly turning (translation shears them by millimetres)
TURNING = 1e-3  # rad of heading change over one sweep: more is "turning"


def sweep_chunks(cfg: LidarConfig, n: int = SWEEP_CHUNKS) -> list[tuple[slice, float]]:
    """Laser-order beam slices of a swept scan and the time of each one's middle beam after the
    stamp; one slice at time 0 for an instantaneous scanner."""
    if cfg.time_increment <= 0:
        return [(slice(0, cfg.beams), 0.0)]
    edges = np.linspace(0, cfg.beams, n + 1).round().astype(int)
    return [(slice(a, b), 0.5 * (a + b - 1) * cfg.time_increment) for a, b in itertools.pairwise(edges)]


def true_ranges(
    poses: np.ndarray,
    segments: np.ndarray,
    legs: np.ndarray,
    leg_radius: float,
    cfg: LidarConfig,
    beams: slice | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free ranges ``(N, beams)`` in laser-frame beam order, the incidence cosine, and the
    index of the segment each beam hit (-1: nothing, or a leg); ``beams``: only this contiguous
    part of the fan."""
    xy, yaw = laser_origins(poses, cfg)
    base = base_angles(cfg)[beams or slice(None)]
    # cast an ascending fan, then put it back in laser order (mirrored when upside down)
    order = np.argsort(base)
    a0, step, n = float(base[order[0]]), increment(cfg), len(base)
    r, cosinc, hit = cast_segments(xy, yaw, segments[:, :2], segments[:, 2:], a0, step, n, cfg.range_max)
    if legs.size:
        r_legs = cast_circles(xy, yaw, legs, leg_radius, a0, step, n)
        people = r_legs < r
        r = np.minimum(r, r_legs)
        cosinc[people] = 1.0
        hit[people] = -1
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    return r[:, inv], cosinc[:, inv], hit[:, inv]


def swept_ranges(
    sample: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
    stamps: np.ndarray,
    segments: np.ndarray,
    legs: np.ndarray,
    leg_radius: float,
    cfg: LidarConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`true_ranges` of scans stamped ``stamps`` (s) for a robot whose poses and yaw rate
    ``sample(times)`` gives, each part of the sweep cast from where the robot is then; also the
    pose of each :func:`sweep_chunks` part ``(scans, chunks, 3)``. Scans taken while turning
    get every part, the others ``STRAIGHT_CHUNKS`` (a coarser split of the same beams)."""
    chunks = sweep_chunks(cfg)
    n, k = len(stamps), len(chunks)
    if k == 1:
        poses = sample(stamps)[0]
        return (*true_ranges(poses, segments, legs, leg_radius, cfg), poses[:, None])
    r, cosinc = np.empty((n, cfg.beams)), np.empty((n, cfg.beams))
    hit = np.empty((n, cfg.beams), np.int64)
    sweep = np.empty((n, k, 3))
    yaw_rate = sample(stamps + 0.5 * cfg.time_increment * cfg.beams)[2]
    turning = np.abs(yaw_rate) * cfg.time_increment * cfg.beams > TURNING
    for sel, parts in ((turning, chunks), (~turning, sweep_chunks(cfg, STRAIGHT_CHUNKS))):
        if not sel.any():
            continue
        for beams, dt in parts:
            at = sample(stamps[sel] + dt)[0]
            r[sel, beams], cosinc[sel, beams], hit[sel, beams] = true_ranges(
                at, segments, legs[sel], leg_radius, cfg, beams
            )
            for j, (b, _) in enumerate(chunks):
                if beams.start <= b.start and b.stop <= beams.stop:
                    sweep[sel, j] = at
    return r, cosinc, hit, sweep


def measure(
    true_r: np.ndarray,
    cosinc: np.ndarray,
    cfg: LidarConfig,
    rng: np.random.Generator,
    surface_dropout: np.ndarray | None = None,
) -> np.ndarray:
    """What the scanner reports: Gaussian noise (``noise_sigma`` plus ``noise_range`` of the
    range), grazing and random dropouts (+inf), a few NaN,
    ``-inf`` below ``range_min``; float32 like the message. ``surface_dropout`` (per beam)
    adds the no-return probability of the surface each beam hits."""
    fin = np.isfinite(true_r)
    sigma = cfg.noise_sigma + cfg.noise_range * np.where(fin, true_r, 0.0)
    r = true_r + rng.normal(0.0, 1.0, true_r.shape) * sigma
    r[~np.isfinite(true_r) | (r > cfg.range_max)] = np.inf
    r[cosinc < np.cos(np.deg2rad(cfg.grazing_deg))] = np.inf
    u = rng.random(true_r.shape)
    r[u < cfg.dropout_prob] = np.inf
    r[(u >= cfg.dropout_prob) & (u < cfg.dropout_prob + cfg.nan_prob)] = np.nan
    if surface_dropout is not None:  # per beam, from the surface it hits (dark, shiny)
        r[rng.random(true_r.shape) < surface_dropout] = np.inf
    r[r < cfg.range_min] = -np.inf
    return r.astype(np.float32)
