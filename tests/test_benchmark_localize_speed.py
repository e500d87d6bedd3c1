"""benchmarks/localize_speed.py's repeats on made-up replay results: the paths run back to back
in each repeat, and the report gives each drive's median with its min and max, and the speed-up
as the median of the same-repeat ratios."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import localize_speed

from bimloc.localizer.replay import ReplayResult

TIMES = np.arange(0.0, 20.0, 0.1)
TRUTH = (TIMES, np.column_stack([TIMES * 0.5, np.zeros_like(TIMES), np.zeros_like(TIMES)]))


def _result(cpu: float, wall: float) -> ReplayResult:
    """A replay of the straight drive in ``TRUTH``, 1 cm to the side, taking ``cpu`` s of CPU."""
    poses = TRUTH[1] + np.array([0.0, 0.01, 0.0])
    return ReplayResult(TIMES, poses, [], [], wall, float(TIMES[-1] - TIMES[0]), cpu)


def test_the_paths_alternate_within_each_repeat() -> None:
    calls: list[bool] = []

    def once(reference: bool) -> ReplayResult:
        calls.append(reference)
        return _result(1.0, 1.0)

    out = localize_speed.repeated(("current", "reference"), 3, once)
    assert calls == [False, True] * 3
    assert [len(v) for v in out.values()] == [3, 3]


def test_the_report_gives_median_min_and_max(capsys: pytest.CaptureFixture[str]) -> None:
    # 19.9 s of data in 1, 0.5 and 2 s of CPU: 19.9x, 39.8x, 9.95x real time (9.95 prints as 10.0); the reference
    # path takes 2, 2 and 3 s: same-repeat ratios 2, 4, 1.5 (the ratio of the medians: 2)
    results = {
        "current": [_result(1.0, 1.1), _result(0.5, 0.6), _result(2.0, 2.2)],
        "reference": [_result(2.0, 2.0), _result(2.0, 2.0), _result(3.0, 3.0)],
    }
    rows = localize_speed.report("drive", TRUTH, results)
    text = capsys.readouterr().out
    assert "  19.9 (10.0-39.8)x real time per CPU second" in text
    assert "   1.0 (0.5-2.0) s CPU" in text
    assert "speed-up    2.00 (1.50-4.00)x CPU" in text
    assert "3 repeat(s))" in text and "DIFFER" not in text
    assert rows["current"][0].ate_rmse == pytest.approx(0.01)
    assert len(rows["current"][1]) == 3


def test_repeats_that_disagree_are_flagged(capsys: pytest.CaptureFixture[str]) -> None:
    other = _result(1.0, 1.0)
    other.poses = other.poses + 0.001
    localize_speed.report("drive", TRUTH, {"current": [_result(1.0, 1.0), other]})
    assert "POSES DIFFER between repeats" in capsys.readouterr().out


def test_repeats_must_be_positive(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        localize_speed.main(["--repeats", "0"])
    assert "--repeats must be at least 1" in capsys.readouterr().err
