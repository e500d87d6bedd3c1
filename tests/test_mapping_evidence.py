"""What counts as evidence that a wall is not there: beams that returned from beyond it, from
more than one viewpoint. Dropouts (+inf), grazing beams and returns just behind a face do not.
Placed with the simulator's true poses, so the SLAM is not under test here."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString
from sim_scans import keyframed_drive

from bimloc.mapping.compare import compare
from bimloc.mapping.config import CompareConfig, GridConfig
from bimloc.mapping.crossing import DROPOUT, GRAZING, SHORT, THROUGH, BeamIndex, crossings
from bimloc.mapping.grid import Beams, beams, build_grid
from bimloc.query.features import MapFeature
from bimloc.sim.synthetic import ring_corridor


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
