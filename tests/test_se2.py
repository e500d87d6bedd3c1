"""The single-pose fast path of bimloc.core.se2 must agree with the vectorised path it shortcuts."""

import numpy as np

from bimloc.core import se2


def test_single_pose_path_equals_vectorised() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(200, 3)) * 3, rng.normal(size=(200, 3)) * 3
    many_c, many_i = se2.compose(a, b), se2.inverse(a)
    for k in range(len(a)):
        assert np.allclose(se2.compose(a[k], b[k]), many_c[k])
        assert np.allclose(se2.inverse(a[k]), many_i[k])
    assert np.all((-np.pi <= many_c[:, 2]) & (many_c[:, 2] < np.pi))


def test_between_and_frames_round_trip() -> None:
    a, b = np.array([1.0, -2.0, 2.5]), np.array([-0.5, 3.0, -2.9])
    assert np.allclose(se2.compose(a, se2.between(a, b)), b)
    pts = np.array([[0.3, 0.1], [-4.0, 2.0]])
    assert np.allclose(se2.to_frame(a, se2.from_frame(a, pts)), pts)
