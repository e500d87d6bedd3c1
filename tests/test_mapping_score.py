"""Per status precision and recall against a drive's truth.json (validation schema)."""

from __future__ import annotations

import numpy as np
import pytest

from bimloc.mapping.compare import Comparison, ElementResult
from bimloc.mapping.score import expected_from_truth, status_score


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
