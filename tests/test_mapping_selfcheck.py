"""The map checks itself before it judges: a second lap that the SLAM placed 15 cm off the first
(a missed loop closure) doubles every wall. Walls must then come out unobserved, with the
reason, never displaced or absent. Poses are the simulator's truth, corrupted on purpose."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from sim_scans import keyframed_drive

from bimloc.mapping.align import Alignment
from bimloc.mapping.compare import compare
from bimloc.mapping.config import CheckConfig, CompareConfig, GridConfig
from bimloc.mapping.grid import beams, build_grid
from bimloc.mapping.selfcheck import alignment_weakness, check_map
from bimloc.sim.synthetic import ring_corridor

FEATS = ring_corridor(width=14, depth=10)
STRONG = Alignment(np.zeros(3), 0.9, 0.01, 1000, True, 5.0)


@pytest.fixture(scope="module")
def laps():
    seq, truth = keyframed_drive(FEATS, 75, 0.01, seed=4)
    s = np.cumsum(np.r_[0, np.hypot(*np.diff(truth[:, :2], axis=0).T)])
    second = s > s[-1] / 2
    bad = truth.copy()
    bad[second, 0] += 0.15  # the second lap 15 cm east of the first
    return seq, truth, bad, second


def test_a_consistent_map_is_trusted(laps) -> None:
    keys, truth, _, _ = laps
    chk = check_map(keys, truth, [], STRONG, CheckConfig())
    assert np.isfinite(chk.residual).sum() > 20  # the revisits were checked
    assert np.nanmax(chk.residual) < 0.03 and not chk.distrusted.any()
    assert chk.weak_alignment == ""


def test_an_inconsistent_map_gives_no_displaced_walls(laps) -> None:
    keys, _, bad, second = laps
    chk = check_map(keys, bad, [], STRONG, CheckConfig())
    assert chk.distrusted[second].mean() > 0.5
    assert np.nanpercentile(chk.residual, 90) > 0.1
    b = beams(keys, bad, 12.0)
    g = build_grid(b, GridConfig())
    # the self-check, the passes' agreement, or the map's offset taken from what the same
    # keyframes saw: each alone withholds the verdicts
    for cfg, distrusted in (
        (CompareConfig(), None),
        (CompareConfig(), chk.distrusted),
        (CompareConfig(pass_agree=np.inf), None),
    ):
        out = compare(FEATS, b, g, cfg, distrusted)
        assert [e.global_id for e in out.elements if e.status in ("displaced", "absent")] == []
        assert any(e.reason for e in out.elements if e.status == "unobserved")


def test_a_column_two_laps_place_apart_gets_no_verdict(laps) -> None:
    """Like a wall, a column the two laps see 15 cm apart is the map disagreeing with itself
    (each lap's returns fitted alone), whatever the map around it says."""
    keys, _, bad, _ = laps
    b = beams(keys, bad, 12.0)
    by = {e.global_id: e for e in compare(FEATS, b, build_grid(b, GridConfig()), CompareConfig()).elements}
    assert by["C-1"].status == "unobserved" and "passes disagree by 0.1" in by["C-1"].reason


def test_weak_alignment_is_named() -> None:
    cfg = CheckConfig()
    assert "inlier ratio 0.055" in alignment_weakness(Alignment(np.zeros(3), 0.055, 0.1, 900, True, 9.0), cfg)
    assert "margin 0.2" in alignment_weakness(Alignment(np.zeros(3), 0.8, 0.01, 900, True, 0.2), cfg)
    assert alignment_weakness(STRONG, cfg) == ""


def test_cross_check_finds_and_blames_the_wrong_trajectory(laps) -> None:
    """The localizer's poses pushed 0.3 m sideways over a stretch: the SLAM is right there (its
    scans land on the walls); then the same bump on the SLAM side: the SLAM is wrong."""
    from bimloc.mapping.crosscheck import cross_check

    keys, truth, _, _ = laps
    bumped = truth.copy()
    stretch = slice(40, 60)
    bumped[stretch, 1] += 0.3
    cc = cross_check(keys, truth, keys.stamps, bumped, FEATS)
    assert len(cc.intervals) == 1 and cc.intervals[0]["keyframes"] == 20
    assert cc.intervals[0]["judged_wrong"] == "localizer" and not cc.slam_wrong.any()
    cc = cross_check(keys, bumped, keys.stamps, truth, FEATS)
    assert cc.slam_wrong[stretch].all() and cc.slam_wrong.sum() == 20
    assert "20 of" in cc.summary()


def test_a_tie_between_slam_and_localizer_distrusts_the_slam(laps) -> None:
    """Both trajectories 15 cm off the truth, on either side: the model fits them alike, so the
    referee cannot say which is wrong; the SLAM's evidence there must not judge walls."""
    from bimloc.mapping.crosscheck import cross_check

    keys, truth, _, _ = laps
    up, down = truth.copy(), truth.copy()
    stretch = slice(40, 60)
    up[stretch, 1] += 0.15
    down[stretch, 1] -= 0.15
    cc = cross_check(keys, up, keys.stamps, down, FEATS)
    assert cc.undecided[stretch].mean() > 0.5
    assert cc.distrusted[stretch].mean() > 0.5 and not cc.distrusted[:30].any()


def test_the_referee_does_not_score_against_elements_found_off_the_model(laps) -> None:
    """The model places both walls of the north corridor 0.3 m north of where they stand, and the
    localizer followed them there: against the model it fits better than the SLAM (right, the
    truth). Against the surfaces the pipeline gives the referee (without the elements the
    comparison found displaced) it does not: the SLAM is not blamed."""
    from shapely import affinity

    from bimloc.mapping.compare import Comparison, ElementResult
    from bimloc.mapping.crosscheck import cross_check
    from bimloc.mapping.pipeline import referee_surfaces

    keys, truth, _, _ = laps
    moved = ("W-N", "I-N")
    model = [
        replace(f, geometry=affinity.translate(f.geometry, 0.0, 0.3)) if f.global_id in moved else f
        for f in FEATS
    ]
    north = truth[:, 1] > 8.0
    pulled = truth.copy()
    pulled[north, 1] += 0.3
    fooled = cross_check(keys, truth, keys.stamps, pulled, model)
    assert north.sum() > 10 and fooled.slam_wrong[north].mean() > 0.5
    found = Comparison(
        [
            ElementResult(
                g, f"urn:{g}", "IfcWall", "wall_face", "displaced", np.array([0.0, 0.3]), 0.0, 1.0, []
            )
            for g in moved
        ],
        [],
    )
    cc = cross_check(keys, truth, keys.stamps, pulled, referee_surfaces(model, found))
    assert not cc.slam_wrong[north].any()


def test_a_tie_takes_the_verdict_of_the_same_disagreement_next_to_it(laps) -> None:
    """The localizer 0.3 m east of the truth along the south corridor, the SLAM right; the end
    walls were found displaced, so the referee scores without them. Only the keyframes that see
    the pilaster's side can tell an east-west shift; the others tie, although the disagreement is
    the same one all along: they take their neighbours' verdict, and the SLAM is not distrusted
    there. Where the gap jumps (0.5 m over the stretch's last keyframes) a tie stays undecided."""
    from bimloc.mapping.crosscheck import cross_check

    keys, truth, _, _ = laps
    ref = [f for f in FEATS if f.global_id not in ("W-E", "W-W")]
    first = np.arange(len(truth)) < len(truth) // 2
    south = first & (truth[:, 1] < 2.5) & (truth[:, 0] > 5.0) & (truth[:, 0] < 9.0)
    pushed = truth.copy()
    pushed[south, 0] += 0.3
    cc = cross_check(keys, truth, keys.stamps, pushed, ref)
    assert south.sum() > 20 and cc.carried[south].sum() > 5
    assert cc.localizer_wrong[south].all() and not cc.distrusted.any()
    last = np.flatnonzero(south)[-6:]
    pushed[last, 0] += 0.2
    cc = cross_check(keys, truth, keys.stamps, pushed, ref)
    assert cc.undecided[last].any() and not cc.carried[last].any()
