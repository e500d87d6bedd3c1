"""Bag replay end to end on simulated bags: the three formats agree, bad bags and a wrong
initial pose give a clear message, glass and disabled features are never associated."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import shapely

from bimloc.core.bag import BagReplay
from bimloc.core.errors import BimlocError
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.evaluate import accuracy
from bimloc.localizer.replay import replay
from bimloc.query.features import MapFeature
from bimloc.sim import scenario as sim
from bimloc.sim.bag import write_bag
from bimloc.sim.config import SimConfig, TrajectoryConfig
from bimloc.sim.synthetic import ring_corridor


def _source(features: list[MapFeature]):
    tree = shapely.STRtree([f.geometry for f in features])

    def near(x: float, y: float, r: float) -> list[MapFeature]:
        return [features[i] for i in tree.query(shapely.Point(x, y).buffer(r)) if features[i].perceivable]

    return near


@pytest.fixture(scope="module")
def run():
    cfg = SimConfig(trajectory=TrajectoryConfig(length=12.0, start=(15.0, 1.5)))
    return sim.simulate(ring_corridor(), cfg, seed=3)


@pytest.fixture(scope="module")
def bags(run, tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bags")
    return {
        fmt: write_bag(run, d / ("r.bag" if fmt == "ros1" else f"r-{fmt}"), fmt)
        for fmt in ("ros1", "ros2-sqlite3", "mcap")
    }


def _replay(path: Path, run, features=None, pose=None):
    feats = features or ring_corridor()
    with BagReplay(path) as bag:
        return replay(
            bag,
            _source(feats),
            run.scan_truth[0] if pose is None else pose,
            1.2,
            LocalizerConfig(query_radius=15.0),
        )


def test_three_formats_give_the_same_accurate_trajectory(run, bags) -> None:
    results = {fmt: _replay(p, run) for fmt, p in bags.items()}
    ref = results["ros1"]
    assert len(ref.poses) == len(run.scan_times)
    for r in results.values():
        assert np.allclose(r.poses, ref.poses, atol=1e-9)
    acc = accuracy(run.scan_times, run.scan_truth, ref.times, ref.poses)
    assert acc.ate_rmse < 0.10, acc  # a short run: must track, not just run
    assert ref.detections and all(len(d.assocs) for d in ref.detections[1:])


def test_tf_static_mount_is_upside_down(bags) -> None:
    with BagReplay(bags["mcap"]) as bag:
        m = bag.sensor.mount
    assert np.allclose(m[:, :2], [[1, 0], [0, -1]], atol=1e-9) and np.isclose(m[0, 2], 0.2)


def test_truncated_bag_is_reported(bags, tmp_path) -> None:
    data = bags["ros1"].read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(BimlocError, match=r"truncated|cannot read"), BagReplay(cut) as bag:
        list(bag.scans())


def test_missing_scan_topic_names_the_topics(bags) -> None:
    with pytest.raises(BimlocError, match=r"no topic /laser.*topics: .*/scan"):
        BagReplay(bags["ros1"], scan_topic="/laser")


def test_wrong_initial_pose_is_reported(run, bags) -> None:
    wrong = run.scan_truth[0] + np.array([0.0, 0.0, 0.0])
    wrong[0] += 5.0  # 5 m along the corridor: walls still line up, the longitudinal fix does not
    wrong[1] += 0.8
    r = _replay(bags["ros1"], run, pose=wrong)
    kinds = {e.kind for e in r.events}
    assert kinds & {"initial-pose", "no-associations", "residuals"}, r.events


def test_glass_and_disabled_features_are_never_associated(run, bags) -> None:
    from collections import Counter

    normal = _replay(bags["ros1"], run)
    counts = Counter(a.feature.iri for d in normal.detections for a in d.assocs)
    (glass_id, _), (off_id, _) = counts.most_common(2)  # the two most used faces
    feats = ring_corridor()
    feats = [dataclasses.replace(f, glass=True) if f.iri == glass_id else f for f in feats]
    feats = [dataclasses.replace(f, perceivable=False) if f.iri == off_id else f for f in feats]
    r = _replay(bags["ros1"], run, features=feats)
    used = {a.feature.iri for d in r.detections for a in d.assocs}
    assert used and glass_id not in used and off_id not in used


def test_cli_names_the_bag_and_the_missing_topic(bags, tmp_path) -> None:
    import subprocess
    import sys

    code = "from bimloc.cli import main; main()"
    args = [
        "localize",
        str(bags["ros1"]),
        "--store",
        str(tmp_path / "st"),
        "--storey",
        "L0",
        "--initial-pose",
        "0",
        "0",
        "0",
        "--scan-topic",
        "/nope",
    ]
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"bimloc: error: {bags['ros1']}: no topic /nope in the bag (topics: "
    )


def test_evaluate_reads_tum_and_reports_ate(run, tmp_path) -> None:
    from typer.testing import CliRunner

    from bimloc.cli import app
    from bimloc.core.tum import write_tum

    est = run.scan_truth.copy()
    est[:, 1] += 0.02  # 2 cm sideways everywhere
    write_tum(tmp_path / "t.tum", run.scan_times, run.scan_truth)
    write_tum(tmp_path / "e.tum", run.scan_times, est)
    out = CliRunner().invoke(
        app, ["evaluate", str(tmp_path / "t.tum"), str(tmp_path / "e.tum"), "--format", "json"]
    )
    assert out.exit_code == 0, out.output
    import json

    acc = json.loads(out.output)
    assert abs(acc["ate_rmse"] - 0.02) < 1e-4 and abs(acc["ate_max"] - 0.02) < 1e-4 and acc["rpe_rmse"] < 1e-4
