"""Loop closures that a wall's two faces would fool: a revisit from inside a room sees the
room side of its wall, the first visit saw the corridor side, 12 cm away."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scripted_drive import scripted_drive

from bimloc.core import se2
from bimloc.mapping.config import MatchConfig, SlamConfig
from bimloc.mapping.slam import Mapper, loop_residual
from bimloc.sim.config import LidarConfig, OdometryConfig


def room_off_a_corridor():
    """A corridor (x 0..1.7) with a room to its east (x 1.7..7, y 0..4) behind a 12 cm wall
    with a door at y 0..0.9; north of the room the wall goes on as the corridor's east side."""
    from bimloc.sim.synthetic import _wall

    walls = [
        ("CW", (0, -4), (0, 7)), ("X0", (1.7, -4), (1.7, 0)), ("X", (1.7, 0.9), (1.7, 7)),
        ("RS", (1.7, 0), (7, 0)), ("RN", (1.7, 4), (7, 4)), ("RE", (7, 0), (7, 4)), ("CN", (0, 7), (1.7, 7)),
    ]  # fmt: skip
    return [f for gid, a, b in walls for f in _wall(gid, a, b, 0.12, False)]


def test_a_loop_from_the_far_side_of_a_wall_does_not_slide_by_its_thickness() -> None:
    # up the corridor along the wall, into the room through the door, to its far end, and back
    # west 1.55 m further north: the revisit sees the wall's room side, the first pass its
    # corridor side (and along x little else: the room's east wall is behind the revisit)
    d = scripted_drive(
        room_off_a_corridor(),
        (0.8, -1.0, np.pi / 2),
        [
            ("go", 1.45),
            ("turn", -np.pi / 2),
            ("go", 5.0),
            ("turn", np.pi / 2),
            ("go", 1.55),
            ("turn", np.pi / 2),
            ("go", 2.5),
        ],
        OdometryConfig(),
        seed=1,
        lidar=LidarConfig(dropout_prob=0.01, rate=10.0),
    )
    first = [i for i in range(len(d.truth)) if d.truth[i, 1] < 0.5 and d.truth[i, 0] < 2.2][::3]
    keys = np.array([*first, len(d.truth) - 3, len(d.truth) - 2, len(d.truth) - 1])
    cfg = replace(SlamConfig(), loop_gap=3, loop_min_path=0.0, loop_window=len(first))
    m = Mapper(d.seq.subset(keys), cfg, MatchConfig(), d.truth[keys[0]])
    m.poses[:] = d.truth[keys]  # the graph's estimate: right, so only the match can be wrong
    k = len(keys) - 1
    m.loop(k)
    assert len(m.pending) == 1  # the match was good enough to be a candidate
    j, _, pose, info = m.pending[0]
    truth = se2.between(d.truth[keys[j]], d.truth[keys[k]])
    t, r = loop_residual(truth, pose, info)
    # matched onto the corridor side's line, the revisit lands 11.5 cm west with full information
    assert t < 0.03 and r < np.radians(0.3), f"loop {t * 100:.1f} cm / {np.degrees(r):.2f} deg off"
