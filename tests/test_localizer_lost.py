"""Re-localisation from semantic features, and the lost-track monitor."""

from __future__ import annotations

import numpy as np
from test_localizer_synth import BEAMS, room, scan

from bimloc.core.bag import Sensor, mount_from_pose
from bimloc.localizer.config import ExtractConfig, LocalizerConfig, LostConfig
from bimloc.localizer.extract import extract, scan_points
from bimloc.localizer.lost import LostMonitor, relocalise


def test_relocalise_finds_the_pose_a_metre_off() -> None:
    truth = np.array([3.0, 2.5, 0.1])
    pts = scan_points(scan(room(), truth, sigma=0.005), BEAMS, mount_from_pose(0, 0, 0), 0.05, 30.0)
    feats = extract(pts, np.zeros(2), ExtractConfig())
    sensor = Sensor(mount_from_pose(0, 0, 0), BEAMS[0], BEAMS[-1], 0.05, 30.0)
    cfg = LocalizerConfig(
        lost=LostConfig(search_radius=1.5, search_step=0.25, search_yaw=0.2, search_yaw_step=0.1)
    )
    found = relocalise(room(), feats, truth + np.array([1.0, -0.75, -0.1]), sensor, 0.9, cfg)
    assert found is not None
    assert np.hypot(*(found[:2] - truth[:2])) <= 0.2 and abs(found[2] - truth[2]) <= 0.06


def test_monitor_reports_no_associations_and_recovery() -> None:
    mon = LostMonitor(LocalizerConfig())
    for i in range(12):
        mon.update(float(i), i, 0.1, 3, [0.5, 0.4, 0.3])  # the first metre: matched
    assert not mon.events
    kinds = [mon.update(float(i), i, 0.1, 0, []) for i in range(12, 60)]
    assert "no-associations" in kinds and mon.lost
    mon.update(60.0, 60, 0.1, 3, [0.5, 0.4, 0.3])
    assert not mon.lost and mon.events[-1].kind == "recovered"


def test_monitor_reports_a_wrong_initial_pose() -> None:
    mon = LostMonitor(LocalizerConfig())
    kinds = [mon.update(float(i), i, 0.1, 0, []) for i in range(12)]
    assert "initial-pose" in kinds
