"""Unit tests of sim/world.py and sim/asbuilt.py: the as-built world from the model's faces."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from bimloc.core.errors import BimlocError
from bimloc.sim import asbuilt
from bimloc.sim.config import Displacement, WorldConfig
from bimloc.sim.synthetic import corridor_and_rooms, ring_corridor
from bimloc.sim.world import _caps, add_unmodelled, box_segments, build_world, geometry_segments


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_geometry_segments_of_lines_and_polygons():
    line = geometry_segments(LineString([(0, 0), (1, 0), (1, 2)]))
    assert line.tolist() == [[0, 0, 1, 0], [1, 0, 1, 2]]
    square = geometry_segments(shapely.box(0, 0, 1, 1))
    assert len(square) == 4 and np.isclose(np.hypot(*(square[:, 2:] - square[:, :2]).T).sum(), 4.0)


def test_caps_close_a_wall_between_its_two_faces():
    faces = [np.array([[0.0, 0.1, 5.0, 0.1]]), np.array([[0.0, -0.1, 5.0, -0.1]])]
    caps = _caps(faces, max_cap=0.6)
    assert sorted(np.round(caps, 6).tolist()) == [[0, 0.1, 0, -0.1], [5, 0.1, 5, -0.1]]
    assert len(_caps(faces, max_cap=0.1)) == 0  # thicker than a cap may be: left open


def test_box_segments_are_a_closed_rotated_rectangle():
    segs = box_segments(1.0, 2.0, 2.0, 1.0, np.pi / 2)
    poly = shapely.Polygon(segs[:, :2])
    assert np.allclose(segs[:, 2:], np.roll(segs[:, :2], -1, axis=0))
    assert poly.area == pytest.approx(2.0) and poly.centroid.coords[0] == pytest.approx((1.0, 2.0))
    x0, y0, x1, y1 = poly.bounds
    assert (x1 - x0, y1 - y0) == pytest.approx((1.0, 2.0))


def test_the_model_as_built_has_every_face_and_glass_is_see_through():
    feats = ring_corridor(glass=("I-N",))
    world = build_world(feats, WorldConfig(), _rng())
    assert set(world.labels) == {f.global_id for f in feats}
    glass = [world.labels.index("I-N")]
    assert (
        not world.visible[np.isin(world.owner, glass)].any()
        and world.visible[~np.isin(world.owner, glass)].all()
    )
    assert {"kind": "glass", "global_id": "I-N", "modelled_as_glass": True} in world.perturbations
    # glass still blocks the robot: it is in the physical lines
    assert (
        world.lines().length
        > shapely.multilinestrings(
            np.stack([world.lidar_segments[:, :2], world.lidar_segments[:, 2:]], axis=1)
        ).length
    )


def test_unknown_global_ids_and_too_many_random_picks_are_refused():
    feats = ring_corridor()
    with pytest.raises(BimlocError, match="no wall or column with GlobalId NOPE"):
        build_world(feats, WorldConfig(missing_ids=("NOPE",)), _rng())
    with pytest.raises(BimlocError, match="cannot pick 9 random walls"):
        build_world(feats, WorldConfig(displaced_random=9), _rng())


def test_a_displacement_by_dx_dy_moves_every_segment_of_the_wall():
    feats = ring_corridor()
    world = build_world(feats, WorldConfig(displaced=(Displacement("I-E", dx=-0.2, dy=0.05),)), _rng())
    model = build_world(feats, WorldConfig(), _rng())
    k, m = world.labels.index("I-E"), model.labels.index("I-E")
    assert np.allclose(world.segments[world.owner == k], model.segments[model.owner == m] + [-0.2, 0.05] * 2)
    (p,) = [p for p in world.perturbations if p["kind"] == "displaced"]
    assert p["offset"] == pytest.approx(np.hypot(0.2, 0.05))


def test_facing_finds_the_wall_across_a_corridor_and_not_through_a_wall():
    feats = corridor_and_rooms()
    by_el = {}
    for f in feats:
        by_el.setdefault(f.global_id, []).append(geometry_segments(f.geometry))
    els = asbuilt.Elements({g: np.vstack(v) for g, v in by_el.items()})
    walls = list(by_el)
    across = asbuilt.facing("K-2", els, (1.2, 4.0), walls)
    assert [(h, round(w, 2)) for h, w, _ in across] == [("W-S", 2.0)]
    # W-N is behind K-2, beyond the rooms, and R-1 stands between parts of them: not "facing"
    # across the corridor width range
    assert "W-N" not in {h for h, _, _ in across}
    assert asbuilt.facing("K-2", els, (0.1, 1.0), walls) == []


def test_clutter_stays_off_the_path_and_out_of_the_walls():
    feats = ring_corridor()
    world = build_world(feats, WorldConfig(), _rng())
    path = LineString([(1.4, 1.4), (28.6, 1.4), (28.6, 18.6), (1.4, 18.6), (1.4, 1.4)])
    cfg = WorldConfig(clutter=6, extra_partitions=2)
    out = add_unmodelled(world, path, 0.55, cfg, _rng(3))
    added = [lab for lab in out.labels if lab.startswith(("clutter:", "partition:"))]
    assert len(added) == 8
    walls = world.lines()
    for lab in added:
        segs = out.segments[out.owner == out.labels.index(lab)]
        poly = shapely.Polygon(segs[:, :2])
        assert path.distance(poly) >= 0.55 and not poly.intersects(walls)


def test_the_glass_wall_opposite_a_displaced_one_is_an_inner_wall():
    """Glass on the outline has the outside behind it: beams through it return nothing, and its
    absence is unobservable. So it is picked among the inner walls, whichever wall is moved."""
    feats = ring_corridor()
    inner, outer = ["I-S", "I-E", "I-N", "I-W"], ["W-S", "W-E", "W-N", "W-W"]
    picked = set()
    for seed in range(12):
        world = build_world(feats, WorldConfig(glass_opposite=1), _rng(seed), inner, outer)
        (p,) = [p for p in world.perturbations if p["kind"] == "glass"]
        (d,) = [q for q in world.perturbations if q["kind"] == "displaced"]
        assert p["global_id"] in inner and d["opposite_glass"] == p["global_id"]
        picked.add(d["global_id"])
    assert picked & set(outer)  # an outer wall may still be the moved one


def test_behind_a_facade_is_the_outside_behind_an_inner_wall_the_storey():
    feats = ring_corridor(columns=False)
    by_el = {}
    for f in feats:
        by_el.setdefault(f.global_id, []).append(geometry_segments(f.geometry))
    els = asbuilt.Elements({g: np.vstack(v) for g, v in by_el.items()})
    walls = list(by_el)
    (h, _, side), *_ = asbuilt.facing("I-N", els, (1.0, 8.0), walls)
    assert h == "W-N" and not asbuilt.behind("I-N", h, side, els)
    (h, _, side), *_ = asbuilt.facing("W-N", els, (1.0, 8.0), walls)
    assert h == "I-N" and asbuilt.behind("W-N", h, side, els)
    assert not asbuilt.behind("W-N", h, side, els, reach=1.0)  # the block's far walls are metres off


def test_with_no_see_through_wall_facing_a_movable_one_the_glass_stands_alone():
    """Only the inner block's south wall may be glass, and no wall faces it across open space
    (the pilaster stands in the corridor): it is glass on its own, the storey behind it on
    both sides, and the displacement goes to a random wall instead."""
    feats = ring_corridor()
    outer = ["W-S", "W-E", "W-N", "W-W"]
    world = build_world(feats, WorldConfig(glass_opposite=1), _rng(), ["I-S"], outer)
    (p,) = [p for p in world.perturbations if p["kind"] == "glass"]
    assert p["global_id"] == "I-S" and p["opposite_of"] is None
    assert len([q for q in world.perturbations if q["kind"] == "displaced"]) == 1
