"""The odometry heading's noise learnt online: a robot whose heading the map shows to be far
better than the configured model gets its heading trusted more (down to ``min_factor``); one
as bad as the model, or one whose heading the map never fixed, keeps the configured noise."""

from __future__ import annotations

import numpy as np
from test_localizer_synth import BEAMS, scan, wall

from bimloc.core import se2
from bimloc.core.bag import Scan, Sensor, mount_from_pose
from bimloc.localizer.config import HeadingNoiseConfig, LocalizerConfig, NoiseConfig
from bimloc.localizer.headingnoise import HeadingNoise
from bimloc.localizer.horizon import Keyframe, odometry_sigmas
from bimloc.localizer.pipeline import Localizer

STEP = 0.15  # m between keyframes


def _factor(heading_error: float, yaw_sigma: float, seed: int = 0, metres: float = 60.0) -> float:
    """Drive straight with an odometry whose heading random-walks by ``heading_error`` times
    the configured per-step sigma; the estimates are the truth with heading sigma ``yaw_sigma``."""
    noise, cfg = NoiseConfig(), HeadingNoiseConfig()
    rng = np.random.default_rng(seed)
    est = HeadingNoise(cfg, noise)
    step_sigma = odometry_sigmas(np.array([STEP, 0.0, 0.0]), noise)[2]
    odom = np.zeros(3)
    cov = np.diag([0.01**2, 0.01**2, yaw_sigma**2])
    for i in range(int(metres / STEP)):
        if i:
            odom = se2.compose(
                odom, np.array([STEP, 0.0, heading_error * step_sigma * rng.standard_normal()])
            )
        truth = np.array([i * STEP, 0.0, 0.0])
        est.update(Keyframe(i, i, 0.1 * i, odom, truth, [], cov=cov))
    return est.factor


def test_a_heading_better_than_configured_is_trusted_more() -> None:
    cfg = HeadingNoiseConfig()
    assert _factor(0.05, 0.001) < 0.3
    assert _factor(0.05, 0.001) >= cfg.min_factor


def test_a_heading_as_bad_as_configured_keeps_the_configured_noise() -> None:
    assert min(_factor(1.0, 0.001, seed=s, metres=120.0) for s in range(3)) > 0.6


def test_a_heading_the_map_did_not_fix_teaches_nothing() -> None:
    # the estimates' heading is no better known than the odometry's: no stretch counts
    assert _factor(0.05, 0.05) == 1.0


def test_the_factor_scales_only_the_heading_sigma() -> None:
    noise = NoiseConfig()
    d = np.array([1.0, 0.0, 0.5])
    full, scaled = odometry_sigmas(d, noise), odometry_sigmas(d, noise, 0.2)
    assert np.allclose(full[:2], scaled[:2])
    assert np.isclose(scaled[2], max(noise.odom_floor, 0.2 * full[2]))


def _turn_sigma(enabled: bool) -> tuple[float, float]:
    """Heading sigma (deg) of the pose after a U-turn on the spot, predicted from the last
    keyframe, after 20 m along a 2 m corridor whose walls fix the heading; exact odometry.
    Also the factor the localizer's odometry factors use."""
    feats = [wall("s", 0, 0, 40, 0), wall("n", 40, 2, 0, 2)]
    sensor = Sensor(mount_from_pose(0, 0, 0), BEAMS[0], BEAMS[-1], 0.05, 8.0)
    cfg = LocalizerConfig(max_range=8.0, heading_noise=HeadingNoiseConfig(enabled=enabled))
    loc = Localizer(lambda x, y, r: feats, sensor, np.array([1.0, 1.0, 0.0]), 1.2, cfg)
    pose = np.zeros(3)
    for i, x in enumerate(np.arange(1.0, 21.0, 0.15)):
        pose = np.array([x, 1.0, 0.0])
        loc.step(Scan(i, 100.0 + i * 0.2, scan(feats, pose, sigma=0.005, seed=i, max_range=8.0), BEAMS, pose))
    turned = pose + np.array([0.0, 0.0, np.pi])
    return float(np.degrees(np.sqrt(loc.covariance(turned)[2, 2]))), loc.horizon.heading_factor


def test_a_localizer_whose_map_showed_a_good_heading_trusts_it_through_a_turn() -> None:
    # the configured noise says a U-turn costs 9 degrees of heading: one wall segment seen
    # next would turn the pose where it liked (a wrong association within the 6.9 degree gate)
    learnt, factor = _turn_sigma(True)
    configured, unchanged = _turn_sigma(False)
    assert configured > 8.0 and unchanged == 1.0
    assert learnt < 3.0 and factor < 0.3
