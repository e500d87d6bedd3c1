"""CARMEN reader on the real benchmark logs (skipped without ../shared/data) and on bad input."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest
from conftest import shared

from bimloc.core import se2
from bimloc.core.errors import BimlocError
from bimloc.mapping.carmen import bearings, read_carmen
from bimloc.mapping.slam import run_slam


def test_intel_log_scans_odometry_and_reference() -> None:
    s = read_carmen(shared("slam-benchmark/intel-corrected.log.gz"))
    assert s.ranges.shape == (910, 180)
    assert s.reference is not None and s.reference.shape == (910, 3)
    # raw odometry, not the echoed corrected pose: they differ for almost every scan
    d = np.hypot(*(s.odom[:, :2] - s.reference[:, :2]).T)
    assert (d > 1e-6).mean() > 0.95
    assert np.allclose(np.diff(s.angles), np.pi / 180)
    assert np.isinf(s.ranges).any() and np.isfinite(s.ranges).mean() > 0.9


def test_short_intel_segment_slam_beats_raw_odometry() -> None:
    s = read_carmen(shared("slam-benchmark/intel-corrected.log.gz")).subset(np.arange(80))
    r = run_slam(s)
    ref = s.reference[r.keyframes]

    def err(p: np.ndarray) -> float:
        e = se2.between(se2.between(ref[:-1], ref[1:]), se2.between(p[:-1], p[1:]))
        return float(np.hypot(e[:, 0], e[:, 1]).mean())

    # against the corrected log (a reference, not ground truth): matching must beat odometry
    assert err(r.poses) < 0.6 * err(s.odom[r.keyframes])
    assert r.local_failures <= 0.1 * len(r.keyframes)


def test_bearings_conventions() -> None:
    assert np.isclose(bearings(361)[-1], np.pi / 2) and np.isclose(bearings(361)[0], -np.pi / 2)
    assert np.isclose(bearings(180)[1] - bearings(180)[0], np.pi / 180)


def _write(path: Path, text: str) -> Path:
    with gzip.open(path, "wt") as fh:
        fh.write(text)
    return path


def test_echo_odom_skipped_and_raw_odom_used(tmp_path: Path) -> None:
    log = (
        "ODOM 1 2 0.1 0 0 0 1.0 h 1.0\n"
        "FLASER 3 1.0 2.0 3.0 5 6 0.5 5 6 0.5 1.0 h 1.0\n"
        "ODOM 5 6 0.5 0 0 0 0 h 0\n"  # the corrected pose echoed: not odometry
        "FLASER 3 1.0 2.0 99.0 7 8 0.6 7 8 0.6 2.0 h 2.0\n"
    )
    s = read_carmen(_write(tmp_path / "a.log.gz", log))
    assert np.allclose(s.odom, [[1, 2, 0.1], [1, 2, 0.1]])
    assert np.allclose(s.reference[1], [7, 8, 0.6])
    assert np.isinf(s.ranges[1, 2])  # beyond max range = no return


@pytest.mark.parametrize(
    "text, msg",
    [
        ("ODOM 0 0 0 0 0 0 0 h 0\nFLASER 3 1.0 2.0\n", "truncated"),
        ("ODOM 0 0 0 0 0 0 0 h 0\nFLASER 3 1.0 x 3 0 0 0 0 0 0 1 h 1\n", "not a CARMEN log"),
        ("PARAM a b c d\n", "no FLASER scans"),
    ],
)
def test_bad_logs_raise_one_line_errors(tmp_path: Path, text: str, msg: str) -> None:
    with pytest.raises(BimlocError, match=msg):
        read_carmen(_write(tmp_path / "bad.log.gz", text))


def test_missing_log(tmp_path: Path) -> None:
    with pytest.raises(BimlocError, match="no such CARMEN log"):
        read_carmen(tmp_path / "nope.log")
