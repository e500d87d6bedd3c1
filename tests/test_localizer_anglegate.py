"""The wall association's angle gate narrows with the pose's heading sigma: a segment 4 degrees
off the wall it would be is that wall when the heading is uncertain by degrees, and is refused
when the heading is known to a fraction of a degree (the fixed 0.12 rad gate alone would take
it, and turn the pose)."""

from __future__ import annotations

import numpy as np
from test_localizer_synth import BEAMS, scan, wall

from bimloc.core.bag import Sensor, mount_from_pose
from bimloc.localizer.associate import associate
from bimloc.localizer.config import AssociateConfig, ExtractConfig
from bimloc.localizer.extract import extract, scan_points
from bimloc.localizer.predict import predict


def _walls_matched(heading_sigma: float) -> int:
    """Wall associations of one scan: the model's wall along y = 0, the one seen turned 4
    degrees about the point beside the robot, at (3, 1) facing along it."""
    t = np.radians(4.0)
    model, seen = [wall("s", 0, 0, 12, 0)], [wall("s", 0, -3 * np.tan(t), 12, 9 * np.tan(t))]
    pose = np.array([3.0, 1.0, 0.0])
    sensor = Sensor(mount_from_pose(0, 0, 0), BEAMS[0], BEAMS[-1], 0.05, 8.0)
    ranges = scan(seen, pose, sigma=0.005, max_range=8.0)
    feats = extract(scan_points(ranges, BEAMS, sensor.mount, 0.05, 8.0), sensor.origin, ExtractConfig())
    visible = predict(model, pose, sensor)
    return len(associate(feats, pose, visible, 1.2, AssociateConfig(), heading_var=heading_sigma**2))


def test_a_segment_degrees_off_is_refused_where_the_heading_is_known() -> None:
    assert _walls_matched(np.inf) == 1  # the fixed gate alone (0.12 rad) takes it
    assert _walls_matched(np.radians(3.0)) == 1  # a heading uncertain by degrees: it may be
    assert _walls_matched(np.radians(0.5)) == 0  # known to half a degree: it is something else
