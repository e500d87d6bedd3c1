"""The culled, multi-pass ray caster against a brute-force reference (every beam x every segment)."""

from __future__ import annotations

import numpy as np
import pytest

from bimloc.sim import raycast


def _brute(origins, yaws, segs, alpha0, step, beams, rmax):
    out = np.full((len(origins), beams), np.inf)
    p, e = segs[:, :2], segs[:, 2:] - segs[:, :2]
    for k, (o, yaw) in enumerate(zip(origins, yaws, strict=True)):
        for b in range(beams):
            d = np.array([np.cos(yaw + alpha0 + b * step), np.sin(yaw + alpha0 + b * step)])
            den = d[0] * e[:, 1] - d[1] * e[:, 0]
            w = p - o
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
                u = (w[:, 0] * d[1] - w[:, 1] * d[0]) / den
            ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (t <= rmax) & (u >= 0) & (u <= 1)
            if ok.any():
                out[k, b] = t[ok].min()
    return out


@pytest.mark.parametrize("fov,beams", [(np.pi, 181), (2 * np.pi, 360), (np.deg2rad(270), 271)])
def test_culled_casting_matches_brute_force(fov, beams):
    rng = np.random.default_rng(1)
    a = rng.uniform(-12, 12, (300, 2))
    segs = np.hstack([a, a + rng.normal(0, 1.5, (300, 2))])
    origins = rng.uniform(-10, 10, (40, 2))
    yaws = rng.uniform(-np.pi, np.pi, 40)
    step = fov / beams
    alpha0 = -fov / 2
    got, cosinc, hit = raycast.cast_segments(origins, yaws, segs, alpha0, step, beams, 20.0)
    ref = _brute(origins, yaws, segs, alpha0, step, beams, 20.0)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    assert np.isfinite(ref).mean() > 0.5 and (np.isfinite(ref) & (ref > 8)).any()  # all passes used
    fin = np.isfinite(got)
    assert (hit[fin] >= 0).all() and (hit[~fin] == -1).all()
    assert ((cosinc[fin] >= 0) & (cosinc[fin] <= 1 + 1e-12)).all()


def test_circles_are_hit_at_their_near_side():
    origins = np.zeros((1, 2))
    centres = np.array([[[3.0, 0.0], [0.0, -2.0]]])
    r = raycast.cast_circles(origins, np.zeros(1), centres, 0.1, -np.pi, np.pi / 2, 4)
    # beams at -pi, -pi/2, 0, pi/2: the one at -pi/2 meets the second leg, the one at 0 the first
    np.testing.assert_allclose(r[0], [np.inf, 1.9, 2.9, np.inf])
