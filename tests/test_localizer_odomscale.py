"""The wheels' distance scale, calibrated online from the localizer's own estimates, reaches
the wheels' error up to the configured limit: the limit bounds how far the wheels read off
(odometry = (1 + s) x distance, |s| <= max_error), so a wheel reading short needs a correction
1 / (1 + s) beyond 1 + max_error."""

from __future__ import annotations

from bimloc.core.bag import BagReplay
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.pipeline import Localizer
from bimloc.sim.bag import write_bag
from bimloc.sim.config import OdometryConfig, SimConfig, TrajectoryConfig
from bimloc.sim.scenario import simulate
from bimloc.sim.synthetic import ring_corridor


def _calibrated(tmp_path, scale_error: float) -> float:
    """The localizer's odometry scale after 40 m round the ring corridor (whose corners and
    columns fix the position along the way) with wheels reading ``1 + scale_error`` times the
    distance, started at the true pose."""
    feats = ring_corridor()
    sim = SimConfig(
        trajectory=TrajectoryConfig(length=40.0, start=(15.0, 1.4)),
        odometry=OdometryConfig(scale_error=scale_error, yaw_scale_error=0.0, heading_bias=0.0),
    )
    run = simulate(feats, sim, seed=1)
    near = [f for f in feats if f.perceivable]
    with BagReplay(write_bag(run, tmp_path / "s.bag", "ros1")) as bag:
        loc = Localizer(lambda x, y, r: near, bag.sensor, run.scan_truth[0], 1.2, LocalizerConfig())
        for scan in bag.scans():
            loc.step(scan)
    loc.finish()
    return loc.odom_scale


def test_wheels_reading_short_by_nearly_the_limit_are_calibrated(tmp_path) -> None:
    # 14 % short: the correction is 1 / 0.86 = 1.163, beyond 1 + max_error = 1.15
    s = -0.14
    assert LocalizerConfig().odometry_scale.max_error > abs(s)
    assert abs(_calibrated(tmp_path, s) - 1.0 / (1.0 + s)) < 0.006
