"""``--initial-pose auto``: the global search finds the pose in a room that has one, refuses a
room that looks the same from two places, and refuses a scan of somewhere else."""

from __future__ import annotations

import numpy as np
from test_localizer_synth import BEAMS, column, scan, wall

from bimloc.core.bag import Scan, Sensor
from bimloc.localizer.config import GlobalConfig
from bimloc.localizer.globalloc import global_localise
from bimloc.query.features import MapFeature

SENSOR = Sensor(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), BEAMS[0], BEAMS[-1], 0.05, 30.0)
CFG = GlobalConfig(window_distance=1.0)


def _scans(features: list[MapFeature], start: np.ndarray) -> list[Scan]:
    """A metre driven straight from ``start``, one scan per 10 cm (odometry exact)."""
    out = []
    for i in range(10):
        pose = start + np.array([0.1 * i * np.cos(start[2]), 0.1 * i * np.sin(start[2]), 0.0])
        out.append(Scan(i, 0.1 * i, scan(features, pose, sigma=0.01, seed=i), BEAMS, pose - start))
    return out


def _l_shaped() -> list[MapFeature]:
    return [
        wall("a", 0, 0, 12, 0),
        wall("b", 12, 0, 12, 5),
        wall("c", 12, 5, 5, 5),
        wall("d", 5, 5, 5, 10),
        wall("e", 5, 10, 0, 10),
        wall("f", 0, 10, 0, 0),
        wall("g", 8, 0, 8, 2),  # a stub partition
        column("k", 2.5, 7.0),
    ]


def test_finds_the_pose_where_the_room_has_one() -> None:
    feats = _l_shaped()
    start = np.array([3.0, 2.0, 0.3])
    r = global_localise(feats, _scans(feats, start), SENSOR, CFG)
    assert r.pose is not None, r.reason
    assert np.hypot(*(r.pose[:2] - start[:2])) < 0.15
    assert abs(r.pose[2] - start[2]) < 0.03


def test_refuses_a_room_that_looks_the_same_from_two_places() -> None:
    feats = [wall("s", 0, 0, 8, 0), wall("e", 8, 0, 8, 8), wall("n", 8, 8, 0, 8), wall("w", 0, 8, 0, 0)]
    r = global_localise(feats, _scans(feats, np.array([2.0, 2.0, 0.0])), SENSOR, CFG)
    assert r.pose is None
    assert "two places" in r.reason and r.rival >= CFG.margin * r.score


def test_refuses_a_scan_of_somewhere_else() -> None:
    elsewhere = [wall(f"z{i}", 0.7 * i, 3 + (i % 3), 0.7 * i + 0.5, 3.3 + (i % 3)) for i in range(20)]
    r = global_localise(_l_shaped(), _scans(elsewhere, np.array([6.0, 0.0, 1.57])), SENSOR, CFG)
    assert r.pose is None
    assert "nowhere" in r.reason or "two places" in r.reason
