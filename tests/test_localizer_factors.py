"""The wall factor: analytic Jacobians against numerical differences, and what it constrains."""

from __future__ import annotations

import gtsam
import numpy as np
import shapely

from bimloc.localizer.associate import Association, wall_prediction
from bimloc.localizer.factors import WallRows, wall_factor, wall_residuals
from bimloc.query.features import MapFeature

FEATURE = MapFeature("urn:f", "wall_face", shapely.LineString([(0, 0), (1, 0)]), "urn:e", "G", "IfcWall")


def _assoc(a, b, z) -> Association:
    return Association(
        FEATURE,
        "wall",
        np.array(z, float),
        np.diag([1e-4, 1e-5]),
        np.array([a, b], float),
        "w",
        np.zeros((2, 2)),
    )


def _numeric(f, pose: gtsam.Pose2, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        cols.append((f(pose.retract(d)) - f(pose.retract(-d))) / (2 * eps))
    return np.stack(cols, axis=1)


def test_wall_jacobians_match_numerical_differences() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.uniform(-5, 5, 2), rng.uniform(-5, 5, 2)
        pose = gtsam.Pose2(*rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi))
        p = np.array([pose.x(), pose.y(), pose.theta()])
        z = np.array([abs(rng.normal(2, 1)), rng.uniform(-3, 3)])
        _, H = wall_residuals(p, a[None], b[None], z[None])

        def f(q: gtsam.Pose2, a=a, b=b, z=z) -> np.ndarray:
            e, _ = wall_residuals(np.array([q.x(), q.y(), q.theta()]), a[None], b[None], z[None])
            return e[0]

        assert np.allclose(H[0], _numeric(f, pose), atol=1e-6)


def test_custom_factor_linearises_to_the_same_jacobian() -> None:
    assocs = [_assoc((0, 2), (5, 2), (1.9, 1.5)), _assoc((3, -1), (3, 4), (2.2, 0.1))]
    rows = WallRows(assocs, np.zeros(2), huber_k=100.0)
    factor = wall_factor([1], rows)
    values = gtsam.Values()
    pose = gtsam.Pose2(0.9, 0.1, 0.05)
    values.insert(1, pose)
    A, _bvec = factor.linearize(values).jacobian()

    def f(q: gtsam.Pose2) -> np.ndarray:
        v = gtsam.Values()
        v.insert(1, q)
        return (
            factor.whitenedError(v)
            if hasattr(factor, "whitenedError")
            else -factor.linearize(v).jacobian()[1]
        )

    assert np.allclose(A, _numeric(f, pose), atol=1e-4)


def test_wall_constrains_distance_and_angle_but_not_position_along_it() -> None:
    a, b = np.array([0.0, 2.0]), np.array([10.0, 2.0])
    rho, alpha, _ = wall_prediction(np.array([1.0, 0.0, 0.0]), a, b)
    assert np.isclose(rho, 2.0) and np.isclose(alpha, np.pi / 2)
    z = np.array([[rho, alpha]])
    e1, _ = wall_residuals(np.array([1.0, 0.0, 0.0]), a[None], b[None], z)
    e2, _ = wall_residuals(np.array([7.0, 0.0, 0.0]), a[None], b[None], z)  # moved along the wall
    e3, _ = wall_residuals(np.array([1.0, 0.3, 0.0]), a[None], b[None], z)  # moved towards it
    e4, _ = wall_residuals(np.array([1.0, 0.0, 0.1]), a[None], b[None], z)  # turned
    assert np.allclose(e1, 0) and np.allclose(e2, 0)
    assert np.isclose(e3[0, 0], -0.3) and np.isclose(e4[0, 1], -0.1)
