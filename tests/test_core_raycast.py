"""The two fast paths of the one ray caster against its brute-force oracle (every ray x every
segment)."""

from __future__ import annotations

import numpy as np
import pytest

from bimloc.core import raycast


def _random_segments(rng: np.random.Generator, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    a = rng.uniform(-12, 12, (n, 2))
    return a, a + rng.normal(0, 1.5, (n, 2))


@pytest.mark.parametrize("fov,beams", [(np.pi, 181), (2 * np.pi, 360), (np.deg2rad(270), 271)])
def test_fan_casting_matches_brute_force(fov, beams):
    rng = np.random.default_rng(1)
    a, b = _random_segments(rng)
    origins = rng.uniform(-10, 10, (40, 2))
    yaws = rng.uniform(-np.pi, np.pi, 40)
    step = fov / beams
    alpha0 = -fov / 2
    got, cosinc, hit = raycast.cast_segments(origins, yaws, a, b, alpha0, step, beams, 20.0)
    ang = alpha0 + step * np.arange(beams)
    for k, (o, yaw) in enumerate(zip(origins, yaws, strict=True)):
        dirs = np.stack([np.cos(yaw + ang), np.sin(yaw + ang)], axis=1)
        ref, seg, _ = raycast.first_hits_brute(o, dirs, a, b, 20.0)
        np.testing.assert_allclose(got[k], ref, rtol=0, atol=1e-9)
        fin = np.isfinite(ref)
        # the segment reported is hit at that range (the oracle's, or one as near: a shared end)
        e = b[hit[k, fin]] - a[hit[k, fin]]
        inc = np.abs(dirs[fin, 0] * e[:, 1] - dirs[fin, 1] * e[:, 0]) / np.hypot(e[:, 0], e[:, 1])
        np.testing.assert_allclose(cosinc[k, fin], inc, atol=1e-12)
        w = a[hit[k, fin]] - o
        t_hit, _, _ = raycast._intersect(w[:, 0], w[:, 1], e[:, 0], e[:, 1], dirs[fin, 0], dirs[fin, 1])
        np.testing.assert_allclose(t_hit, ref[fin], rtol=0, atol=1e-9)
        assert (hit[k, fin] == seg[fin]).mean() > 0.99
    ref_all = np.isfinite(got)
    assert ref_all.mean() > 0.5 and (ref_all & (got > 8)).any()  # all passes used
    assert (hit[~ref_all] == -1).all() and (cosinc[~ref_all] == 1).all()


def test_fan_casting_sees_through_nothing_at_a_shared_corner():
    # two walls meeting at (2, 0); the beam along +x hits exactly the corner
    a = np.array([[2.0, -1.0], [2.0, 0.0]])
    b = np.array([[2.0, 0.0], [2.0, 1.0]])
    r, _, hit = raycast.cast_segments(np.zeros((1, 2)), np.zeros(1), a, b, 0.0, 1.0, 1, 10.0)
    assert r[0, 0] == pytest.approx(2.0) and hit[0, 0] in (0, 1)
    dist, seg, along = raycast.first_hits(np.zeros(2), np.array([[1.0, 0.0]]), a, b, 10.0)
    assert dist[0] == pytest.approx(2.0) and seg[0] == 0 and along[0] == pytest.approx(1.0)


def test_circles_are_hit_at_their_near_side():
    origins = np.zeros((1, 2))
    centres = np.array([[[3.0, 0.0], [0.0, -2.0]]])
    r = raycast.cast_circles(origins, np.zeros(1), centres, 0.1, -np.pi, np.pi / 2, 4)
    # beams at -pi, -pi/2, 0, pi/2: the one at -pi/2 meets the second leg, the one at 0 the first
    np.testing.assert_allclose(r[0], [np.inf, 1.9, 2.9, np.inf])
