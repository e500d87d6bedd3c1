"""A face's direction is known only as well as its ends: a short face standing a degree or two turned
(a stub, a cabinet side, a traced fragment) does not turn a heading that a long wall beside it
fixes, while the long wall's own angle keeps its weight."""

from __future__ import annotations

import numpy as np
from test_localizer_synth import BEAMS, scan, wall

from bimloc.core.bag import Scan, Sensor, mount_from_pose
from bimloc.localizer.associate import face_turn_var
from bimloc.localizer.config import AssociateConfig, LocalizerConfig
from bimloc.localizer.pipeline import Localizer


def _worst_heading_error(tolerance_aware: bool) -> tuple[float, int]:
    """Drive along a 2 m corridor whose south wall (30 m) is as modelled, and whose north side
    is one 1.3 m face standing turned 1.5 degrees about its middle; exact odometry, true start.
    Returns the worst heading error (deg) while the short face is matched, and how often."""
    t = np.radians(1.5)
    half = 0.65 * np.array([np.cos(t), np.sin(t)])
    model = [wall("s", 0, 0, 30, 0), wall("stub", 10.65 + 0.65, 2, 10.65 - 0.65, 2)]
    built = [model[0], wall("stub", *(np.array([10.65, 2.0]) + half), *(np.array([10.65, 2.0]) - half))]
    sensor = Sensor(mount_from_pose(0, 0, 0), BEAMS[0], BEAMS[-1], 0.05, 8.0)
    # off: every face as sure of its direction as the model's angle sigma says
    cfg = LocalizerConfig(max_range=8.0, associate=AssociateConfig(face_turn=tolerance_aware))
    loc = Localizer(lambda x, y, r: model, sensor, np.array([4.0, 1.0, 0.0]), 1.2, cfg)
    worst, seen = 0.0, 0
    for i, x in enumerate(np.arange(4.0, 14.0, 0.15)):
        pose = np.array([x, 1.0, 0.0])
        loc.step(Scan(i, 100.0 + 0.2 * i, scan(built, pose, sigma=0.005, seed=i, max_range=8.0), BEAMS, pose))
        d = loc.detections[-1]
        if any(a.feature.iri.endswith("stub") for a in d.assocs):
            seen += 1
            worst = max(worst, abs(float(np.degrees(d.pose[2]))))
    return worst, seen


def test_a_short_turned_face_does_not_turn_the_heading_a_long_wall_fixes() -> None:
    aware, n_aware = _worst_heading_error(True)
    naive, n_naive = _worst_heading_error(False)
    assert n_aware >= 3 and n_naive >= 3  # the stub is matched either way
    assert naive > 0.3  # counted as sure as the long wall, it turns the pose a third of its turn
    assert aware < 0.5 * naive


def test_the_turn_of_a_face_follows_its_length() -> None:
    a = np.zeros(2)
    short, long = face_turn_var(a, np.array([1.2, 0.0]), 0.01), face_turn_var(a, np.array([12.0, 0.0]), 0.01)
    assert np.isclose(np.sqrt(short), np.sqrt(2) * 0.01 / 1.2)
    assert np.isclose(short / long, 100.0)
