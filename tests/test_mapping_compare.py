"""Comparison on simulated runs with known as-built perturbations (bimloc.sim): glass, displaced
walls, furniture, people. Statuses are scored against the simulator's list by GlobalId."""

from __future__ import annotations

import numpy as np
import pytest
from sim_scans import from_sim

from bimloc.mapping.metrics import trajectory_error
from bimloc.mapping.pipeline import MapComparison, map_and_compare
from bimloc.mapping.score import score
from bimloc.sim.config import Displacement, LidarConfig, SimConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.scenario import SimRun, simulate
from bimloc.sim.synthetic import ring_corridor

FEATS = ring_corridor(width=14, depth=10, glass=("I-N",))


def sim(length: float, seed: int, **world) -> SimRun:
    cfg = SimConfig(
        world=WorldConfig(**world),
        trajectory=TrajectoryConfig(length=length),
        lidar=LidarConfig(beams=360, rate=10),
    )
    return simulate(FEATS, cfg, seed=seed)


@pytest.fixture(scope="module")
def loop() -> tuple[SimRun, MapComparison]:
    run = sim(45, 3, displaced=(Displacement("I-S", 0.25), Displacement("W-E", -0.15)), clutter=2, people=2)
    # the initial pose is off by 10 cm / 1 degree: the alignment has to fix it
    mc = map_and_compare(from_sim(run), FEATS, run.scan_truth[0] + np.array([0.1, -0.1, 0.02]))
    return run, mc


def test_every_perturbed_element_gets_its_status(loop) -> None:
    run, mc = loop
    s = score(mc.comparison, run)
    assert s.wrong == [] and s.false_alarms == []
    assert sorted(s.correct) == ["I-N", "I-S", "W-E"]
    assert max(s.offset_errors.values()) <= 0.03
    assert s.precision == 1.0 and s.recall == 1.0


def test_unperturbed_elements_confirmed_and_displacement_direction(loop) -> None:
    _, mc = loop
    by = {e.global_id: e for e in mc.comparison.elements}
    for gid in ("W-N", "W-S", "W-W", "I-E", "I-W", "C-1", "C-2"):
        assert by[gid].status == "confirmed", gid
    assert by["I-S"].offset[1] == pytest.approx(0.25, abs=0.03)  # moved +y, into the block
    assert by["W-E"].offset[0] == pytest.approx(0.15, abs=0.03)
    assert abs(by["I-S"].angle) < 0.01


def test_furniture_is_unmodelled_and_people_are_not_structure(loop) -> None:
    run, mc = loop
    s = score(mc.comparison, run)
    assert s.unmodelled_objects == 2 and s.unmodelled_found == 2
    assert s.unmodelled_spurious == 0  # the two walkers left nothing behind


def test_slam_trajectory_against_ground_truth(loop) -> None:
    run, mc = loop
    e = trajectory_error(mc.poses, run.scan_truth[mc.slam.keyframes])
    assert e["ate_rmse_m"] < 0.03 and e["ate_max_m"] < 0.06
    assert mc.alignment.ok


def test_short_run_without_loop_gives_unobserved_not_guesses() -> None:
    run = sim(45, 3, displaced=(Displacement("I-S", 0.25), Displacement("W-E", -0.15)))
    short = from_sim(run).subset(np.arange(25))  # 2.5 s of a 45 m loop
    mc = map_and_compare(short, FEATS, run.scan_truth[0])
    s = score(mc.comparison, run)
    assert s.false_alarms == [] and [w for w in s.wrong if w[2] != "unobserved"] == []
    statuses = [e.status for e in mc.comparison.elements]
    assert statuses.count("unobserved") >= 5
    assert len(mc.comparison.elements) == 10  # every element is reported
