"""A wall that stands elsewhere than the model says: its offset variable absorbs the map error
(the estimate no longer follows it), and the write-back says which element did not fit."""

from __future__ import annotations

import re
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from test_localizer_factors import _assoc

from bimloc.core.bag import BagReplay
from bimloc.localizer.config import HorizonConfig, LocalizerConfig
from bimloc.localizer.evaluate import accuracy
from bimloc.localizer.explain import explain
from bimloc.localizer.factors import WallRows, wall_factor
from bimloc.localizer.replay import replay
from bimloc.localizer.writeback import RunWriter
from bimloc.query.store import EmbeddedStore
from bimloc.sim.bag import write_bag
from bimloc.sim.config import Displacement, OdometryConfig, SimConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.scenario import simulate
from bimloc.sim.synthetic import ring_corridor


def test_offset_jacobian_matches_numerical_differences() -> None:
    # the robot sees one wall from each side: d rho / d offset is +1 for one, -1 for the other
    assocs = [_assoc((0, 2), (5, 2), (1.9, 1.5)), _assoc((3, -1), (3, 4), (2.2, 0.1))]
    rows = WallRows(assocs, np.zeros(2), huber_k=100.0, wall=[0, 1])
    factor = wall_factor([1], rows, [2, 3])
    values = gtsam.Values()
    values.insert(1, gtsam.Pose2(0.9, 0.1, 0.05))
    values.insert(2, np.array([0.03]))
    values.insert(3, np.array([-0.02]))
    A, _ = factor.linearize(values).jacobian()

    def err(o2: float, o3: float) -> np.ndarray:
        v = gtsam.Values()
        v.insert(1, gtsam.Pose2(0.9, 0.1, 0.05))
        v.insert(2, np.array([o2]))
        v.insert(3, np.array([o3]))
        return -factor.linearize(v).jacobian()[1]

    eps = 1e-6
    num = np.stack(
        [
            (err(0.03 + eps, -0.02) - err(0.03 - eps, -0.02)) / (2 * eps),
            (err(0.03, -0.02 + eps) - err(0.03, -0.02 - eps)) / (2 * eps),
        ],
        axis=1,
    )
    assert np.allclose(A[:, 3:], num, atol=1e-4)
    assert np.count_nonzero(np.abs(A[:, 3:]) > 1e-9, axis=0).tolist() == [1, 1]  # rho rows only


def test_unknown_offset_mode_is_refused() -> None:
    from bimloc.core.errors import BimlocError

    with pytest.raises(BimlocError, match="wall_offsets"):
        HorizonConfig(wall_offsets="maybe")


def _run(tmp_path, displaced: bool, cfg: LocalizerConfig, writer: RunWriter | None = None):
    feats = ring_corridor(glass=("I-S",))
    sim = SimConfig(
        trajectory=TrajectoryConfig(length=12.0, start=(15.0, 1.4)),
        odometry=OdometryConfig(scale_error=0.06, yaw_scale_error=0.02, heading_bias=0.006),
        world=WorldConfig(displaced=(Displacement("W-E", offset=0.12),) if displaced else ()),
    )
    run = simulate(feats, sim, seed=0)
    bag_path = write_bag(run, tmp_path / f"r{displaced}{cfg.horizon.wall_offsets}.bag", "ros1")
    near = [f for f in feats if f.perceivable]
    with BagReplay(bag_path) as bag:
        res = replay(
            bag, lambda x, y, r: near, run.scan_truth[0], 1.2, cfg, writer.keyframe if writer else None
        )
    return accuracy(run.scan_times, run.scan_truth, res.times, res.poses)


def test_displaced_wall_is_corrected_and_flagged(tmp_path) -> None:
    store = EmbeddedStore(tmp_path / "st")
    writer = RunWriter(store, "moved", tmp_path / "r.bag", "urn:storey", {})
    on = _run(tmp_path, True, LocalizerConfig(), writer)
    writer.finish({})
    report = {e["global_id"]: e for e in explain(store, "moved")["elements"]}
    store.close()
    off_cfg = LocalizerConfig(horizon=replace(HorizonConfig(), wall_offsets="off"))
    off = _run(tmp_path, True, off_cfg)
    # without the offset the estimate follows the wall by most of its 12 cm
    assert off.ate_max > 0.08
    assert on.ate_rmse < 0.5 * off.ate_rmse and on.ate_max < 0.06
    assert not report["W-E"]["fits"]
    assert abs(report["W-E"]["offset"] - 0.12) < 0.03
    assert all(e["fits"] for g, e in report.items() if g != "W-E")

    from typer.testing import CliRunner

    from bimloc.cli import app

    out = CliRunner().invoke(
        app, ["explain", "--store", str(tmp_path / "st"), "--run", "moved"], env={"COLUMNS": "200"}
    )
    assert out.exit_code == 0, out.output
    (line,) = [x for x in out.output.splitlines() if "W-E" in x]
    assert "DOES NOT FIT" in line
    assert abs(abs(float(re.search(r"(-?[\d.]+) cm", line).group(1))) - 12.0) < 3.0
    assert out.output.count("DOES NOT FIT") == 1
    # along this corridor only W-E, which moved, fixes x: explain says the pose was degenerate
    table = out.output.split("(DEGENERATE)", 1)[1]
    (weak,) = [int(m.group(1)) for m in re.finditer(r"│ (\d+) deg ", table)]
    assert weak % 180 in (0, 1, 179)  # uncertain along x (an axis: 180 deg is 0 deg)


def test_offsets_leave_an_undisturbed_run_alone(tmp_path) -> None:
    on = _run(tmp_path, False, LocalizerConfig())
    off = _run(tmp_path, False, LocalizerConfig(horizon=replace(HorizonConfig(), wall_offsets="off")))
    assert on.ate_rmse < 0.02 and on.ate_rmse <= off.ate_rmse * 1.1 + 1e-3


def test_one_side_of_a_corridor_moved_beyond_the_gate(tmp_path) -> None:
    # the south corridor's inner wall stands 0.35 m into the 2.5 m corridor (beyond the 0.25 m
    # distance gate); the outer wall, the far end and odometry are right
    feats = ring_corridor(columns=False)
    sim = SimConfig(
        trajectory=TrajectoryConfig(length=14.0, start=(12.0, 1.4)),
        odometry=OdometryConfig(scale_error=0.06, yaw_scale_error=0.02, heading_bias=0.006),
        world=WorldConfig(displaced=(Displacement("I-S", dx=0.0, dy=-0.35),)),
    )
    run = simulate(feats, sim, seed=3)
    bag_path = write_bag(run, tmp_path / "c35.bag", "ros1")
    store = EmbeddedStore(tmp_path / "st")
    writer = RunWriter(store, "c35", bag_path, "urn:storey", {})
    near = [f for f in feats if f.perceivable]
    with BagReplay(bag_path) as bag:
        res = replay(bag, lambda x, y, r: near, run.scan_truth[0], 1.2, LocalizerConfig(), writer.keyframe)
    writer.finish({})
    report = {e["global_id"]: e for e in explain(store, "c35")["elements"]}
    store.close()
    acc = accuracy(run.scan_times, run.scan_truth, res.times, res.poses)
    assert acc.ate_max < 0.05, acc
    assert not report["I-S"]["fits"]
    assert abs(abs(report["I-S"]["offset"]) - 0.35) < 0.03, report["I-S"]
    assert all(e["fits"] for g, e in report.items() if g != "I-S"), report


def test_unknown_kernels_are_refused() -> None:
    from bimloc.core.errors import BimlocError
    from bimloc.localizer.config import NoiseConfig

    with pytest.raises(BimlocError, match="wall_offset_kernel"):
        NoiseConfig(wall_offset_kernel="tukey")
    with pytest.raises(BimlocError, match="map_point_kernel"):
        NoiseConfig(map_point_kernel="l1")
