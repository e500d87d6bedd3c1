"""The fast visibility path equals the reference one: the angular-culling ray caster against
brute force, the per-run geometry cache against preparing each answer from scratch, and a
whole replay on both paths."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from test_localizer_synth import column, corner, wall

from bimloc.core.bag import BagReplay, Sensor
from bimloc.core.raycast import first_hits, first_hits_brute
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.geometry import GeometryCache, prepare
from bimloc.localizer.predict import Prediction, predict
from bimloc.localizer.replay import replay
from bimloc.query.features import MapFeature


@pytest.mark.parametrize("seed", range(40))
def test_culled_caster_equals_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    k = int(rng.integers(0, 120))
    a = rng.uniform(-15, 15, (k, 2))
    b = a + rng.normal(0, 3, (k, 2))
    b[: k // 4] = a[: k // 4] + rng.normal(0, 1e-3, (k // 4, 2))  # tiny faces
    origin = a[0].copy() if seed % 5 == 0 and k else rng.uniform(-3, 3, 2)  # on a face's end
    fov = (np.pi, 2 * np.pi, 1.0)[seed % 3]
    sign = (-1) ** seed  # an upside-down laser's fan turns the other way
    ang = rng.uniform(-4, 4) + sign * np.linspace(0, fov, int(rng.integers(1, 721)))
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    for r in (np.inf, 8.0):
        fast, slow = first_hits(origin, dirs, a, b, r), first_hits_brute(origin, dirs, a, b, r)
        for x, y in zip(fast, slow, strict=True):
            np.testing.assert_array_equal(x, y)


def _offices() -> list[MapFeature]:
    """A row of 4 x 4 m rooms with door gaps, a column in each, and their corners."""
    feats: list[MapFeature] = []
    for i in range(6):
        x = 4.0 * i
        feats += [
            wall(f"s{i}", x, 0, x + 4, 0),
            wall(f"n{i}", x + 4, 4, x, 4),
            wall(f"w{i}a", x, 0, x, 1.5),
            wall(f"w{i}b", x, 2.5, x, 4),
            column(f"c{i}", x + 2.0, 1.0 + 0.3 * i, 0.15),
            corner(f"k{i}a", x, 0),
            corner(f"k{i}b", x, 4),
        ]
    return feats


def _key(p: Prediction) -> tuple:
    walls = sorted((w.feature.iri, *w.a.round(9), round(w.s0, 9), round(w.s1, 9)) for w in p.walls)
    return walls, sorted(v.landmark for v in p.points)


def test_geometry_cache_equals_prepare_along_a_path() -> None:
    feats = _offices()
    tree = shapely.STRtree([f.geometry for f in feats])
    sensor = Sensor(np.array([[1.0, 0.0, 0.2], [0.0, -1.0, 0.0]]), -np.pi / 2, np.pi / 2, 0.05, 30.0)
    cache = GeometryCache()
    radius = 3.0  # small: many vertices fall near an answer's edge
    seen = 0
    for x in np.linspace(0.5, 23.5, 47):
        centre = np.array([x, 2.0 + np.sin(x)])
        answer = [feats[i] for i in tree.query(shapely.Point(*centre), predicate="dwithin", distance=radius)]
        fast, slow = cache.prepare(answer, centre, radius), prepare(answer)
        np.testing.assert_array_equal(fast.A, slow.A)
        assert sorted(fast.vertex_keys) == sorted(slow.vertex_keys)
        for yaw in (0.0, 2.0, -2.5):
            pose = np.array([*centre, yaw])
            a = predict(fast, pose, sensor)
            assert _key(a) == _key(predict(slow, pose, sensor, caster=first_hits_brute))
            seen += len(a.points)
    assert seen > 50  # corners and column vertices were in view


def test_replay_gives_the_same_poses_on_both_paths(tmp_path) -> None:
    from bimloc.sim.bag import write_bag
    from bimloc.sim.config import SimConfig, TrajectoryConfig
    from bimloc.sim.scenario import simulate
    from bimloc.sim.synthetic import ring_corridor

    feats = ring_corridor()
    run = simulate(feats, SimConfig(trajectory=TrajectoryConfig(length=8.0, start=(15.0, 1.5))), seed=5)
    bag = write_bag(run, tmp_path / "r.bag", "ros1")
    tree = shapely.STRtree([f.geometry for f in feats])

    def near(x: float, y: float, r: float) -> list[MapFeature]:
        return [feats[i] for i in tree.query(shapely.Point(x, y), predicate="dwithin", distance=r)]

    poses = []
    for reference in (False, True):
        with BagReplay(bag) as b:
            res = replay(b, near, run.scan_truth[0], 1.2, LocalizerConfig(), reference=reference)
        poses.append(res.poses)
    np.testing.assert_allclose(poses[0], poses[1], atol=1e-9)
