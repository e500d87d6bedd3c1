"""Re-localisation from semantic features, and the lost-track monitor: a search refused in
a corridor is tried again further on."""

from __future__ import annotations

import numpy as np
from test_localizer_replay import _source
from test_localizer_synth import BEAMS, room, scan

from bimloc.core.bag import BagReplay, Sensor, mount_from_pose
from bimloc.localizer.config import ExtractConfig, LocalizerConfig, LostConfig
from bimloc.localizer.extract import extract, scan_points
from bimloc.localizer.lost import LostMonitor, relocalise
from bimloc.localizer.replay import replay
from bimloc.sim.bag import write_bag
from bimloc.sim.config import SimConfig, TrajectoryConfig
from bimloc.sim.scenario import simulate
from bimloc.sim.synthetic import ring_corridor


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


def test_lost_in_a_corridor_is_found_where_a_column_comes_into_view(tmp_path) -> None:
    """Started 0.8 m across a 60 m ring's south corridor (beyond every gate; the corridor's end
    out of range), the track is lost within the first metre; there the scene fits all along the
    corridor, so the search refuses. Near the column C-1 (x = 30 m) it is unique: the search
    must be tried again by then."""
    ring = ring_corridor(width=60.0)
    route = TrajectoryConfig(length=16.0, mode="route", waypoints=((18.0, 1.35), (34.0, 1.35)))
    run = simulate(ring, SimConfig(trajectory=route), seed=1)
    guess = run.scan_truth[0] + np.array([0.0, 0.8, 0.0])
    with BagReplay(write_bag(run, tmp_path / "r.bag", "ros1")) as bag:
        r = replay(bag, _source(ring), guess, 1.2, LocalizerConfig())
    kinds = [e.kind for e in r.events]
    assert kinds[0] in ("initial-pose", "no-associations") and "relocalised" in kinds, r.events
    found = next(e for e in r.events if e.kind == "relocalised")
    assert found.stamp > r.events[0].stamp  # not the first search: the corridor was ambiguous there
    last = r.times >= r.times[-1] - 2.0
    truth = np.array([run.scan_truth[np.searchsorted(run.scan_times, t)] for t in r.times[last]])
    assert np.max(np.hypot(*(r.poses[last, :2] - truth[:, :2]).T)) < 0.1
