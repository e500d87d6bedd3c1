"""A scripted drive for SLAM tests: straight legs and turns on the spot through a storey map,
rendered with the simulator's world, ray caster, range noise and odometry model.

The simulator plans wall-following loops; the failure cases of SLAM are elsewhere: a robot
that stops at a dead end and turns round on the spot, where odometry's rotation (scaled by a
few per cent) is the only motion there is. This builds exactly such a drive, nothing else.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from bimloc.mapping.scans import ScanSequence
from bimloc.query.features import MapFeature
from bimloc.sim import sensor
from bimloc.sim.config import LidarConfig, OdometryConfig, WorldConfig
from bimloc.sim.odometry import simulate_odometry
from bimloc.sim.world import build_world


@dataclass(frozen=True)
class Drive:
    seq: ScanSequence  # scans + drifting odometry, truth as the reference (storey frame)
    truth: np.ndarray  # (N, 3) base pose at each scan, storey frame
    segments: np.ndarray  # (S, 4) the as-built world the scans were cast against


def legs(
    start: Sequence[float], script: Sequence[tuple[str, float]], speed: float, yaw_rate: float, rate: float
):
    """Poses at ``rate`` Hz along ``script``: ``("go", metres)`` straight ahead, ``("turn", rad)``
    on the spot (positive = left), each with a smooth (cosine) speed profile; one second
    standing still at the start and the end."""
    pose = np.asarray(start, float)
    out = [np.repeat(pose[None], int(rate), 0)]
    for kind, amount in script:
        span = abs(amount) / (speed if kind == "go" else yaw_rate)
        n = max(int(np.ceil(2 * span * rate)), 2)  # the cosine profile peaks at twice the mean speed
        u = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n + 1)[1:])
        if kind == "go":
            c, s = np.cos(pose[2]), np.sin(pose[2])
            seg = np.column_stack([pose[0] + c * amount * u, pose[1] + s * amount * u, np.full(n, pose[2])])
        elif kind == "turn":
            seg = np.column_stack([np.full(n, pose[0]), np.full(n, pose[1]), pose[2] + amount * u])
        else:
            raise ValueError(kind)
        out.append(seg)
        pose = seg[-1]
    out.append(np.repeat(pose[None], int(rate), 0))
    return np.vstack(out)


def scripted_drive(
    features: Sequence[MapFeature],
    start: Sequence[float],
    script: Sequence[tuple[str, float]],
    odometry: OdometryConfig,
    seed: int = 0,
    speed: float = 0.6,
    yaw_rate: float = 0.5,
    lidar: LidarConfig | None = None,
    world: WorldConfig | None = None,
    clearance: float = 0.3,
) -> Drive:
    """Render ``script`` (see :func:`legs`) from ``start`` (x, y, yaw in the storey frame)."""
    lid = lidar or LidarConfig()
    rng_w, rng_o, rng_l = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    w = build_world(features, world or WorldConfig(), rng_w)
    rate = 50.0
    truth = legs(start, script, speed, yaw_rate, rate)
    segs = w.segments
    gap = shapely.LineString(truth[:, :2]).distance(
        shapely.multilinestrings(np.stack([segs[:, :2], segs[:, 2:]], 1))
    )
    if gap < clearance:
        raise ValueError(f"the scripted route passes {gap:.2f} m from a wall (clearance {clearance} m)")
    times = np.arange(len(truth)) / rate
    odom, _ = simulate_odometry(times, truth, odometry, rng_o)
    step = max(1, round(rate / lid.rate))  # scans at the nearest whole divisor of the pose rate
    idx = np.arange(0, len(truth), step)
    true_r, cosinc, _ = sensor.true_ranges(truth[idx], w.lidar_segments, np.zeros((len(idx), 0, 2)), 0.0, lid)
    r = sensor.measure(true_r, cosinc, lid, rng_l).astype(float)
    r[(r < lid.range_min) | (r > lid.range_max)] = np.inf
    seq = ScanSequence(
        stamps=times[idx],
        odom=odom[idx],
        ranges=r,
        angles=sensor.base_angles(lid),
        laser=np.array([lid.mount_xyz[0], lid.mount_xyz[1], 0.0]),
        max_range=float(lid.range_max),
        reference=truth[idx].copy(),
        source=f"scripted:seed={seed}",
    )
    return Drive(seq, truth[idx], w.lidar_segments)


def dead_end_corridor() -> list[MapFeature]:
    """A 16 m corridor, 1.4 m clear, with rooms behind doors on both sides, closed at its west
    end and ending in an exterior door at its east end (beyond it: nothing to see), every wall
    at 0 or 90 degrees: where a robot turns on the spot and its scans see least."""
    from bimloc.sim.synthetic import _wall

    t = 0.2
    walls = [
        ("N1", (0, 1.5), (2.5, 1.5)), ("N2", (3.4, 1.5), (6.5, 1.5)), ("N3", (7.4, 1.5), (10.5, 1.5)),
        ("N4", (11.4, 1.5), (16, 1.5)), ("S1", (0, -0.1), (4.5, -0.1)), ("S2", (5.4, -0.1), (8.5, -0.1)),
        ("S3", (9.4, -0.1), (12.5, -0.1)), ("S4", (13.4, -0.1), (16, -0.1)),
        ("W", (0, -3.5), (0, 4.5)), ("E1", (16, -3.5), (16, 0.2)), ("E2", (16, 1.2), (16, 4.5)),
        ("BN", (0, 4.5), (16, 4.5)), ("BS", (0, -3.5), (16, -3.5)),
        ("PN1", (5, 1.5), (5, 4.5)), ("PN2", (11, 1.5), (11, 4.5)),
        ("PS1", (7, -0.1), (7, -3.5)), ("PS2", (13, -0.1), (13, -3.5)),
    ]  # fmt: skip
    return [f for gid, a, b in walls for f in _wall(gid, a, b, t, False)]
