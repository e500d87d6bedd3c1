"""What counts as evidence that a wall is not there: beams that returned from beyond it, from
more than one viewpoint. Dropouts (+inf), grazing beams and returns just behind a face do not.
Placed with the simulator's true poses, so the SLAM is not under test here."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString
from sim_scans import keyframed_drive

from bimloc.mapping.compare import compare
from bimloc.mapping.config import CompareConfig, GridConfig
from bimloc.mapping.crossing import DROPOUT, GRAZING, SHORT, THROUGH, BeamIndex, crossings
from bimloc.mapping.grid import Beams, beams, build_grid
from bimloc.mapping.scans import ScanSequence
from bimloc.query.features import MapFeature
from bimloc.sim.synthetic import _wall, ring_corridor


def hidden_wall() -> list[MapFeature]:
    """A wall 1.5 m outside the ring's south wall (an annex): built and modelled, never in view
    (the south wall hides it), but beams that hit the south wall and dropped out run across it."""
    out = []
    for side, y in (("L", -1.45), ("R", -1.55)):
        out.append(
            MapFeature(
                iri=f"urn:test:face/H-1/{side}",
                kind="wall_face",
                geometry=LineString([(4.0, y), (10.0, y)] if side == "L" else [(10.0, y), (4.0, y)]),
                element="urn:test:IfcWallStandardCase_H-1",
                global_id="H-1",
                ifc_class="IfcWallStandardCase",
            )
        )
    return out


FEATS = ring_corridor(width=14, depth=10, glass=("I-N",)) + hidden_wall()


@pytest.fixture(scope="module")
def drive():
    """A lap of the ring with 5 % dropouts (real scanners give 1 %; more makes the case plain)."""
    return keyframed_drive(FEATS, 40, 0.05, seed=11)


def judged(seq, poses):
    b = beams(seq, poses, 12.0)
    g = build_grid(b, GridConfig())
    return {e.global_id: e for e in compare(FEATS, b, g, CompareConfig()).elements}


def test_crossing_kinds() -> None:
    # a face along x from (0, 1) to (4, 1); beams cast from below it
    o = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [0.0, 0.9]])
    d = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [np.cos(0.05), np.sin(0.05)]])
    length = np.array([3.0, 1.2, 12.0, 6.0])
    returned = np.array([True, True, False, True])
    b = Beams(o, d, length, returned & (length < 12), np.arange(4), returned)
    c = crossings(np.array([0.0, 1.0]), np.array([4.0, 1.0]), BeamIndex.build(b), 0.6, np.deg2rad(75))
    kind = dict(zip(c.scan.tolist(), c.kind.tolist(), strict=True))
    assert kind == {0: THROUGH, 1: SHORT, 2: DROPOUT, 3: GRAZING}
    assert c.position[c.scan == 0][0] == pytest.approx(1.0)


def test_dropouts_never_make_a_hidden_wall_absent(drive) -> None:
    seq, poses = drive
    by = judged(seq, poses)
    hid = by["H-1"]
    crossed = sum(r.crossings.get("dropout", 0) for _, r in hid.features)
    assert crossed > 20  # dropouts were traced across it: the case the rule is for
    assert sum(r.crossings.get("through", 0) for _, r in hid.features) == 0
    assert hid.status == "unobserved"
    assert by["I-N"].status == "absent"  # the glass is still seen through
    assert [g for g, e in by.items() if e.status in ("absent", "displaced") and g != "I-N"] == []


def test_absent_needs_more_than_one_viewpoint(drive) -> None:
    seq, poses = drive
    # the keyframe nearest the middle of the glass wall I-N (y = 7.3), repeated: one viewpoint
    k = int(np.argmin(np.hypot(poses[:, 0] - 7.0, poses[:, 1] - 8.6)))
    one = judged(seq.subset(np.full(6, k)), np.repeat(poses[k : k + 1], 6, 0))["I-N"]
    assert one.status == "unobserved" and "one viewpoint" in one.reason
    # the same stretch driven: the beams through it come from points metres apart
    near = np.flatnonzero(np.hypot(poses[:, 0] - 7.0, poses[:, 1] - 8.6) < 2.5)
    many = judged(seq.subset(near), poses[near])["I-N"]
    assert many.status == "absent"
    assert max(r.viewpoints for _, r in many.features) >= 1.0


def test_a_map_off_the_model_by_more_than_the_tolerance_moves_no_wall(drive) -> None:
    """The whole map 10 cm east of the model (twice the tolerance), as a SLAM map drifts
    locally: every wall facing east or west is 10 cm off, none is displaced relative to its
    neighbours, so none may be called displaced (judged against one another they agree)."""
    seq, poses = drive
    shifted = poses + np.array([0.10, 0.0, 0.0])
    by = judged(seq, shifted)
    assert [g for g, e in by.items() if e.status == "displaced"] == []
    assert all(by[g].status == "confirmed" for g in ("W-E", "W-W", "I-E", "I-W"))
    assert by["I-N"].status == "absent"


def test_glass_with_nothing_behind_it_is_unobserved_and_says_why() -> None:
    """Glass on the building's outline (``W-N``): every beam through it goes outside and returns
    nothing, as from a dark wall. It stays unobserved, with the reason; the glass wall inside
    (``I-N``, the inner block behind it) is absent, crossed by returns from beyond."""
    feats = ring_corridor(width=14, depth=10, glass=("I-N", "W-N"))
    seq, poses = keyframed_drive(feats, 40, 0.01, seed=11)
    b = beams(seq, poses, 12.0)
    by = {e.global_id: e for e in compare(feats, b, build_grid(b, GridConfig()), CompareConfig()).elements}
    facade = by["W-N"]
    assert sum(r.crossings.get("dropout", 0) for _, r in facade.features) > 1000
    assert sum(r.crossings.get("through", 0) for _, r in facade.features) == 0
    assert facade.status == "unobserved"
    assert "crossed only by dropouts" in facade.reason and "no return from beyond" in facade.reason
    assert by["I-N"].status == "absent" and by["I-N"].reason == ""


def _hall_drive(end_x: float, xs: np.ndarray | None = None) -> tuple[ScanSequence, np.ndarray]:
    """A 3 m wide hall 30 m long, scanned (0.25 deg, exact ranges to 30 m) from points on its
    axis at ``xs`` (default 20 between x = 4 and 9 m); its east end wall stands at ``end_x``
    (modelled at 30), seen through a 1.4 m gap between two fins at x = 27: from the default
    points everything at that end lies 18-26 m away, beyond the grid's 12 m."""
    world = [
        LineString([(0, 0), (31, 0)]),
        LineString([(0, 3), (31, 3)]),
        LineString([(0, 0), (0, 3)]),
        LineString([(end_x, 0), (end_x, 3)]),
        shapely.box(27.0, 0.0, 27.2, 0.8).exterior,
        shapely.box(27.0, 2.2, 27.2, 3.0).exterior,
    ]
    lines = shapely.union_all(world)
    xs = np.linspace(4.0, 9.0, 20) if xs is None else xs
    poses = np.stack([xs, np.full(len(xs), 1.5), np.zeros(len(xs))], 1)
    angles = np.linspace(-np.pi, np.pi, 1440, endpoint=False)
    ranges = np.full((len(xs), len(angles)), np.inf)
    for k, p in enumerate(poses):
        for j, a in enumerate(angles):
            u = np.array([np.cos(a), np.sin(a)])
            hit = shapely.get_coordinates(shapely.intersection(LineString([p[:2], p[:2] + 30 * u]), lines))
            if len(hit):
                ranges[k, j] = float(np.hypot(*(hit - p[:2]).T).min())
    seq = ScanSequence(np.arange(float(len(xs))), poses, ranges, angles, np.zeros(3), 30.0)
    return seq, poses


HALL = (  # walls 0.2 m thick, by their centre lines
    _wall("S", (0, -0.1), (30, -0.1), 0.2, False)
    + _wall("N", (0, 3.1), (30, 3.1), 0.2, False)
    + _wall("E", (30.1, 0), (30.1, 3), 0.2, False)
    + _wall("F1", (27.1, 0), (27.1, 0.8), 0.2, False)
    + _wall("F2", (27.1, 2.2), (27.1, 3), 0.2, False)
)


def test_a_wall_seen_only_from_beyond_12_m_head_on_is_judged() -> None:
    """Met head-on, a return from 20-26 m is placed across the wall about as well as one from
    12 m met at a slant (range noise along the beam; the map's heading error times the lever
    along the wall): the end wall moved 0.2 m west is displaced, the fins beside it where the
    model says are confirmed. A hard 12 m cut gave both no verdict."""
    seq, poses = _hall_drive(29.8)
    b = beams(seq, poses, 12.0)
    by = {e.global_id: e for e in compare(HALL, b, build_grid(b, GridConfig()), CompareConfig()).elements}
    assert by["E"].status == "displaced" and by["E"].offset == pytest.approx([-0.2, 0.0], abs=0.01)
    assert by["F1"].status == "confirmed" and by["F2"].status == "confirmed"
    seq, poses = _hall_drive(30.0)  # as modelled: nothing flagged
    b = beams(seq, poses, 12.0)
    by = {e.global_id: e for e in compare(HALL, b, build_grid(b, GridConfig()), CompareConfig()).elements}
    assert [g for g, e in by.items() if e.status in ("displaced", "absent")] == []
    assert by["E"].status == "confirmed"


def test_far_returns_do_not_add_to_a_face_seen_from_near() -> None:
    """The end wall seen from afar (x = 4-9 m) on a pass the map placed 8 cm east, then, 25
    keyframes later (blank here: the robot elsewhere), from 2-5 m on a pass placed right: judged
    from its near returns it is displaced 0.2 m. Mixed with the far ones, the far pass's map
    error would make the two passes disagree by 8 cm, and give no verdict."""
    xs = np.r_[np.linspace(4.0, 9.0, 20), np.full(25, 9.0), np.linspace(24.5, 27.5, 8)]
    seq, poses = _hall_drive(29.8, xs)
    ranges = seq.ranges.copy()
    ranges[20:45] = np.inf
    placed = poses + np.where(xs[:, None] < 10, [0.08, 0.0, 0.0], 0.0)
    b = beams(replace(seq, ranges=ranges), placed, 12.0)
    by = {e.global_id: e for e in compare(HALL, b, build_grid(b, GridConfig()), CompareConfig()).elements}
    assert by["E"].status == "displaced" and by["E"].offset == pytest.approx([-0.2, 0.0], abs=0.01)


def test_a_far_return_counts_where_it_is_placed_as_well_as_a_near_one() -> None:
    """The error bound is the largest a return within 12 m can have (met grazing at 12 m): every
    near return is within it, a far one head-on too, a far one at a slant (a lever along the
    wall beyond 12 m) is not."""
    from bimloc.mapping.compare import Evidence

    cfg = CompareConfig()
    bound = max(cfg.range_sigma + cfg.range_sigma_per_m * 12.0, 12.0 * cfg.heading_sigma)
    n = np.array([1.0, 0.0])
    incidence = np.radians([0.0, 0.0, 89.9, 45.0, 5.0, 60.0])
    reach = np.array([3.0, 12.0, 12.0, 11.0, 24.0, 24.0])
    ev = Evidence(
        np.zeros((6, 2)), -np.stack([np.cos(incidence), np.sin(incidence)], 1), np.zeros(6, int),
        np.full(6, -1), None, None, {}, np.zeros(1, bool), np.zeros((1, 2)), reach, 12.0, bound,
    )  # fmt: skip
    assert (ev.error(np.arange(6), n, cfg) <= bound + 1e-9).tolist() == [True, True, True, True, True, False]
