"""Per status precision and recall against a drive's truth.json (validation schema)."""

from __future__ import annotations

import numpy as np
import pytest

from bimloc.mapping.compare import Comparison, ElementResult
from bimloc.mapping.score import expected_from_truth, status_score, unobservable
from bimloc.sim.synthetic import ring_corridor


def _el(gid: str, status: str, off=(0.0, 0.0)) -> ElementResult:
    return ElementResult(gid, f"urn:{gid}", "IfcWall", "wall_face", status, np.array(off), 0.0, 1.0, [])


def test_status_score_against_truth_json() -> None:
    truth = {
        "glass_walls": ["G"],
        "missing_walls": ["M"],
        "displaced_walls": {"D": [0.0, -0.35], "E": [0.2, 0.0]},
        "modelled_glass_walls": ["CW"],
        "unchanged_walls": ["U1", "U2", "U3"],
    }
    expected, ignore = expected_from_truth(truth)
    cmp = Comparison(
        [
            _el("G", "absent"),
            _el("M", "unobserved"),
            _el("D", "displaced", (0.0, -0.33)),
            _el("E", "absent"),
            _el("CW", "absent"),  # known glass: neither an error found nor a false alarm
            _el("U1", "confirmed"),
            _el("U2", "absent"),
            _el("U3", "unobserved"),
        ],
        [],
    )
    s = status_score(cmp, expected, ignore=ignore)
    assert s.precision == {"displaced": 1.0, "absent": pytest.approx(1 / 3)}
    assert s.recall == {"displaced": 0.5, "absent": 0.5}
    assert s.offset_errors == {"D": pytest.approx(0.02)}
    assert s.unchanged_flagged == [("U2", "absent")]
    assert ("M", "absent", "unobserved") in s.missed and ("E", "displaced", "absent") in s.missed


def test_an_absence_with_nothing_behind_it_is_unobservable() -> None:
    """Along the ring's north corridor: the outer north wall gone leaves nothing behind it (the
    outside), the inner one the block's walls behind it; with those out of range, or from one
    place only, neither is observable."""
    feats = ring_corridor(width=14, depth=10)
    x = np.linspace(1.5, 12.5, 23)
    lap = np.stack([x, np.full_like(x, 8.65), np.zeros_like(x)], 1)
    gone = {"W-N": ("absent", None), "I-N": ("absent", None)}
    assert unobservable(feats, gone, lap, 30.0) == {"W-N"}
    inner = {"I-N": ("absent", None)}
    assert unobservable(feats, inner, lap[8:15], 2.5) == {"I-N"}  # the walls behind out of range
    assert unobservable(feats, inner, lap[[10, 10]], 30.0) == {"I-N"}  # one viewpoint
    # moved walls: the inner block's north wall (moved into the block) is in view from the
    # corridor's straight part, its south wall (behind the block) never
    moved = {"I-N": ("displaced", np.array([0.0, -0.1])), "I-S": ("displaced", np.array([0.0, -0.3]))}
    assert unobservable(feats, moved, lap[4:19], 30.0) == {"I-S"}


def test_unobservable_errors_are_counted_apart_from_the_recall() -> None:
    expected = {"G": ("absent", None), "F": ("absent", None)}
    cmp = Comparison([_el("G", "absent"), _el("F", "unobserved")], [])
    assert status_score(cmp, expected).recall["absent"] == 0.5
    s = status_score(cmp, expected, unseeable={"F"})
    assert s.recall["absent"] == 1.0 and s.unobservable == {"F": "unobserved"}
    assert s.precision["absent"] == 1.0
