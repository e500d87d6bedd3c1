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
