"""A simulated run (:class:`bimloc.sim.scenario.SimRun`) as the mapping layer's
:class:`ScanSequence`, with the ground truth kept as the reference. Test glue: the mapping
layer reads recordings, it does not know the simulator."""

from __future__ import annotations

import numpy as np

from bimloc.mapping.scans import ScanSequence
from bimloc.mapping.sources import interp_pose


def from_sim(run) -> ScanSequence:
    """A :class:`bimloc.sim.scenario.SimRun` (ground truth kept as the reference)."""
    from bimloc.sim import sensor

    lid = run.config.lidar
    r = run.ranges.astype(float)
    r[(r < lid.range_min) | (r > lid.range_max)] = np.inf
    return ScanSequence(
        stamps=run.scan_times,
        odom=interp_pose(run.scan_times, run.times, run.odom),
        ranges=np.where(np.isnan(r), np.nan, r),
        angles=sensor.base_angles(lid),
        laser=np.array([lid.mount_xyz[0], lid.mount_xyz[1], 0.0]),
        max_range=float(lid.range_max),
        reference=run.scan_truth.copy(),
        source=f"sim:seed={run.seed}",
    )


def keyframed_drive(features, length: float, dropout: float, seed: int, beams: int = 360, rate: float = 10):
    """A simulated drive of ``length`` m through ``features`` (``dropout``: share of beams lost),
    as the keyframes (every 0.15 m or 0.15 rad) of its :class:`ScanSequence` and their true
    poses."""
    from bimloc.sim.config import LidarConfig, SimConfig, TrajectoryConfig, WorldConfig
    from bimloc.sim.scenario import simulate

    cfg = SimConfig(
        trajectory=TrajectoryConfig(length=length),
        lidar=LidarConfig(beams=beams, rate=rate, dropout_prob=dropout),
        world=WorldConfig(),
    )
    run = simulate(features, cfg, seed=seed)
    seq = from_sim(run)
    k = seq.keyframes(0.15, 0.15)
    return seq.subset(k), run.scan_truth[k]
