"""The map -> storey alignment far from the storey's origin: a start-heading error turns the
whole map about the start, which the fit must undo in one rigid transform."""

from __future__ import annotations

import numpy as np
import pytest

from bimloc.core import se2
from bimloc.mapping.align import align, model_segments, sample_segments


def _hall():
    """A 40 x 12 m hall 8-48 m east and 0-12 m south of the storey origin, with four rooms
    along its north side and two partitions in it."""
    from bimloc.sim.synthetic import _wall

    walls = [
        ((8, 0), (48, 0)), ((8, -12), (48, -12)), ((8, 0), (8, -12)), ((48, 0), (48, -12)),
        ((16, 0), (16, -3)), ((24, 0), (24, -3)), ((32, 0), (32, -3)), ((40, 0), (40, -3)),
        ((20, -8), (28, -8)), ((36, -6), (36, -10)),
    ]  # fmt: skip
    return [f for i, (a, b) in enumerate(walls) for f in _wall(f"W{i}", a, b, 0.12, False)]


@pytest.mark.parametrize("degrees", [-3.2, 5.0])
def test_a_start_heading_error_far_from_the_origin_is_undone(degrees: float) -> None:
    feats = _hall()
    rng = np.random.default_rng(0)
    pts, _, _ = sample_segments(model_segments(feats), 0.05)
    pts = pts + rng.normal(0, 0.01, pts.shape)
    # the map as a heading error at the start (the hall's south-east corner) draws it
    start = np.array([44.5, -11.0, 0.0])
    error = se2.compose(se2.compose(start, np.array([0.3, 0.2, np.radians(degrees)])), se2.inverse(start))
    a = align(se2.from_frame(error, pts), feats)
    left = se2.compose(a.transform, error)  # the identity if the fit undid the error
    assert abs(np.degrees(left[2])) < 0.05, (
        f"{np.degrees(left[2]):.2f} deg left"
    )  # 0.38 / 1.5 about the origin
    assert np.abs(se2.from_frame(left, pts) - pts).max() < 0.03
    assert a.inlier_ratio > 0.8
