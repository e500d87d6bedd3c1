"""Split-and-merge extraction on ray-cast scans whose lines are known."""

from __future__ import annotations

import numpy as np
from test_localizer_synth import BEAMS, room, scan

from bimloc.localizer.config import ExtractConfig
from bimloc.localizer.extract import extract, scan_points

IDENTITY = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _features(pose: np.ndarray, sigma: float = 0.01, seed: int = 1):
    r = scan(room(), pose, sigma=sigma, seed=seed)
    pts = scan_points(r, BEAMS, IDENTITY, 0.05, 30.0)
    return extract(pts, np.zeros(2), ExtractConfig())


def test_lines_of_a_room_are_recovered_with_honest_covariance() -> None:
    pose = np.array([2.0, 3.0, 0.0])
    f = _features(pose)
    long = [s for s in f.segments if s.length > 1.0]
    # in the base frame: south wall rho=3 alpha=-pi/2, north rho=3 alpha=pi/2, east rho=8 alpha=0
    expected = {(3.0, -np.pi / 2), (3.0, np.pi / 2), (8.0, 0.0)}
    for rho, alpha in expected:
        best = min(long, key=lambda s: abs(s.rho - rho) + abs(np.angle(np.exp(1j * (s.alpha - alpha)))))
        z = np.array([best.rho - rho, np.angle(np.exp(1j * (best.alpha - alpha)))])
        assert abs(z[0]) < 0.01 and abs(z[1]) < 0.005
        # the fit's covariance is consistent with the error (chi2 with 2 dof, loose bound)
        assert z @ np.linalg.solve(best.cov, z) < 20.0


def test_column_gives_a_convex_l_shape_at_its_corner() -> None:
    # from (3, 1) the column (6, 2) +-0.2 shows its west and south faces, edge at (5.8, 1.8)
    pose = np.array([3.0, 1.0, 0.0])
    f = _features(pose, sigma=0.003)
    convex = [ls for ls in f.lshapes if ls.convex]
    corner = np.array([5.8 - 3.0, 1.8 - 1.0])
    assert any(np.hypot(*(ls.point - corner)) < 0.02 for ls in convex)
    # room corners seen from inside are concave
    concave = [ls for ls in f.lshapes if not ls.convex]
    assert any(np.hypot(*(ls.point - np.array([7.0, -1.0]))) < 0.03 for ls in concave)


def test_invalid_ranges_are_dropped_and_mirror_mount_flips_beams() -> None:
    r = np.array([1.0, np.inf, -np.inf, np.nan, 2.0, 0.01, 50.0])
    a = np.linspace(-0.3, 0.3, len(r))
    upside_down = np.array([[1.0, 0.0, 0.1], [0.0, -1.0, 0.0]])  # roll = pi about x
    pts = scan_points(r, a, upside_down, 0.05, 30.0)
    assert len(pts) == 2
    assert np.allclose(pts[0], [0.1 + np.cos(-0.3), np.sin(0.3)])
