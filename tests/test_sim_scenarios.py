"""Seeded drives (bimloc.sim.scenarios): the files, the as-built truth in the validation drives'
schema, the cache, and a drive on a real office model."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import shared

from bimloc.core import tum
from bimloc.sim import scenarios
from bimloc.sim.scenarios import DriveSpec, cache_key, model_path, seeded_drive, storey_map

SHORT = DriveSpec(length=40.0, clutter=1, people=1)


@pytest.fixture(scope="module")
def example_drive(tmp_path_factory):
    cache = tmp_path_factory.mktemp("drives")
    return cache, seeded_drive("example", "Level 0", 3, SHORT, cache=cache)


def test_a_seeded_drive_has_a_bag_a_truth_and_the_as_built_truth(example_drive):
    _, drive = example_drive
    bag, truth, pert = drive  # unpacks as (bag, truth, perturbations)
    assert bag.is_file() and truth.is_file() and pert.is_file()
    doc = json.loads(pert.read_text())
    for key in ("glass_walls", "displaced_walls", "unchanged_walls", "initial_pose_guess", "duration_s",
                "path_length_m", "scans", "odometry_drift_final_m", "storey"):  # fmt: skip
        assert key in doc
    displaced = doc["displaced_walls"]
    assert len(displaced) == SHORT.displaced + SHORT.corridor + SHORT.glass_opposite
    offsets = np.hypot(*np.array(list(displaced.values())).T)
    assert offsets.max() <= SHORT.max_offset + 1e-9 and (offsets > 0.25).any()  # beyond the gate
    assert len(doc["glass_walls"]) == 1
    groups = [
        set(doc["glass_walls"]),
        set(displaced),
        set(doc["unchanged_walls"]),
        set(doc["modelled_glass_walls"]),
    ]
    assert sum(map(len, groups)) == len(set().union(*groups))  # each wall in one group only
    walls = {f.global_id for f in storey_map(model_path("example"), "Level 0") if f.kind == "wall_face"}
    assert set().union(*groups) == walls
    corridor = [p for p in doc["run"]["perturbations"] if "corridor_opposite" in p]
    assert len(corridor) == 1 and corridor[0]["corridor_opposite"] in doc["unchanged_walls"]
    assert doc["path_length_m"] >= SHORT.length
    assert any(abs(t["angle_rad"]) > np.deg2rad(150) for t in doc["turns_in_place"])
    t, poses = tum.read_tum(truth)
    assert len(t) > 100 and np.hypot(*(poses[0, :2] - doc["initial_pose_guess"][:2])) < 1.5
    # the drift target: worst odometry error along the drive, 10 % of the distance
    assert doc["odometry_drift_max_m"] == pytest.approx(SHORT.drift * doc["path_length_m"], rel=0.05)


def test_the_bag_holds_the_scans_with_dropouts_at_the_stated_rate(example_drive):
    from rosbags.highlevel import AnyReader

    _, drive = example_drive
    doc = json.loads(drive.perturbations.read_text())
    with AnyReader([drive.bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/scan"]
        ranges = np.array([reader.deserialize(raw, c.msgtype).ranges for c, _, raw in reader.messages(conns)])
    assert len(ranges) == doc["scans"]
    assert np.isnan(ranges).mean() == pytest.approx(SHORT.nan, rel=0.2)
    assert np.isposinf(ranges).mean() >= SHORT.dropout  # dropouts, plus grazing and out of range


def test_a_cached_drive_is_served_again_and_other_parameters_make_another(example_drive, monkeypatch):
    cache, drive = example_drive
    stamp = drive.bag.stat().st_mtime_ns
    again = seeded_drive("example", "Level 0", 3, SHORT, cache=cache)
    assert again == drive and again.bag.stat().st_mtime_ns == stamp
    assert [p.name for p in cache.iterdir() if not p.name.startswith(".")] == [drive.bag.parent.name]
    # other map code (a query edit) that gives the same features: one more map build, same drive
    monkeypatch.setattr(scenarios, "MAP_CODE", ("ontology",))
    assert seeded_drive("example", "Level 0", 3, SHORT, cache=cache) == drive
    assert drive.bag.stat().st_mtime_ns == stamp and len(list((cache / ".maps").iterdir())) == 2
    other = DriveSpec(length=40.0, clutter=1, people=1, max_offset=0.4)
    key = cache_key("f" * 16, "building.ifc", "Level 0", 3, SHORT)
    assert cache_key("f" * 16, "building.ifc", "Level 0", 3, other) != key
    assert cache_key("f" * 16, "building.ifc", "Level 0", 4, SHORT) != key
    assert cache_key("e" * 16, "building.ifc", "Level 0", 3, SHORT) != key  # other features
    monkeypatch.setattr(scenarios, "SIM_CODE", ("sim",))  # other simulator code
    assert cache_key("f" * 16, "building.ifc", "Level 0", 3, SHORT) != key


def test_the_features_digest_sees_every_field_and_the_exact_geometry():
    import shapely

    features = storey_map(model_path("example"), "Level 0")
    digest = scenarios.features_digest(features)
    wall = next(i for i, f in enumerate(features) if f.kind == "wall_face")
    moved = shapely.affinity.translate(features[wall].geometry, 1e-9)
    for change in (
        {"geometry": moved},
        {"glass": not features[wall].glass},
        {"perceivable": not features[wall].perceivable},
    ):
        other = [*features[:wall], dataclasses.replace(features[wall], **change), *features[wall + 1 :]]
        assert scenarios.features_digest(other) != digest, change


def test_an_unknown_model_or_storey_is_refused_in_one_line(tmp_path):
    from bimloc.core.errors import BimlocError

    with pytest.raises(BimlocError, match="no IFC model here") as exc:
        seeded_drive(tmp_path / "nope.ifc", "Level 0", 0, cache=tmp_path)
    with pytest.raises(BimlocError, match="no storey 'Level 9'") as exc:
        seeded_drive("example", "Level 9", 0, cache=tmp_path)
    assert "\n" not in str(exc.value)


@pytest.mark.slow
def test_a_seeded_drive_through_office_a_is_long_and_drivable(tmp_path):
    import shapely

    from bimloc.sim.scenario import simulate

    shared("ifc/Office_A_20110811.ifc")
    features = storey_map(shared("ifc/Office_A_20110811.ifc"), "Level 1")
    cfg = DriveSpec().config(1)
    # the drive as benchmarks get it, but fewer beams: the route and the world are the point here
    run = simulate(
        features, dataclasses.replace(cfg, lidar=dataclasses.replace(cfg.lidar, rate=5.0, beams=90))
    )
    assert run.motion.length >= 100.0
    assert shapely.LineString(run.truth[:, :2]).distance(run.world.lines()) >= cfg.trajectory.robot_radius
    kinds = [p for p in run.perturbations if p["kind"] == "displaced"]
    assert len(kinds) == 4 and max(p["offset"] for p in kinds) <= 0.5
    assert sum(abs(a) > np.deg2rad(150) for _, _, a in run.motion.turns) >= 2


def test_every_companion_has_the_validation_schema():
    """``bimloc simulate``'s companion (describe) lists the as-built truth the same way."""
    from bimloc.sim import SimConfig, simulate
    from bimloc.sim.config import Displacement, LidarConfig, TrajectoryConfig, WorldConfig
    from bimloc.sim.synthetic import ring_corridor
    from bimloc.sim.truth import describe

    cfg = SimConfig(
        trajectory=TrajectoryConfig(length=10.0),
        lidar=LidarConfig(rate=5.0, beams=90),
        world=WorldConfig(displaced=(Displacement("W-E", 0.2),), glass_ids=("I-N",), missing_ids=("I-W",)),
    )
    doc = json.loads(json.dumps(describe(simulate(ring_corridor(glass=("I-S",)), cfg, seed=0))))
    assert doc["displaced_walls"] == {"W-E": [pytest.approx(-0.2), pytest.approx(0.0)]}
    assert doc["glass_walls"] == ["I-N"] and doc["modelled_glass_walls"] == ["I-S"]
    assert doc["missing_walls"] == ["I-W"]
    assert doc["unchanged_walls"] == ["I-E", "W-N", "W-S", "W-W"]
