"""Round columns are judged as one closed footprint (issue 6): a small round column beside a wall
was reported ``absent`` because its ~8 cm outline edges were judged one by one and the free
cells just outside an edge (beams grazing past) counted as beams crossing it."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point
from sim_scans import from_sim

from bimloc.mapping.pipeline import map_and_compare
from bimloc.query.features import MapFeature
from bimloc.sim.config import Displacement, LidarConfig, SimConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.scenario import simulate
from bimloc.sim.synthetic import BASE, ring_corridor


def _round(gid: str, x: float, y: float) -> MapFeature:
    return MapFeature(
        iri=f"{BASE}column/{gid}",
        kind="column",
        geometry=Point(x, y).buffer(0.2, quad_segs=12),  # 48 edges of ~2.6 cm
        element=f"{BASE}IfcColumn_{gid}",
        global_id=gid,
        ifc_class="IfcColumn",
    )


# 0.45 m between each column and the inner face of the west outer wall (x = 0.1)
FEATS = [*ring_corridor(width=14, depth=10), _round("R-1", 0.75, 4.0), _round("R-2", 0.75, 6.5)]


def _by_id(world: WorldConfig) -> dict:
    cfg = SimConfig(
        world=world, trajectory=TrajectoryConfig(length=45), lidar=LidarConfig(beams=360, rate=10)
    )
    run = simulate(FEATS, cfg, seed=3)
    mc = map_and_compare(from_sim(run), FEATS, run.scan_truth[0])
    return {e.global_id: e for e in mc.comparison.elements}


def test_round_columns_beside_a_wall_confirmed_and_a_missing_one_absent() -> None:
    by = _by_id(WorldConfig(missing_ids=("R-2",)))
    assert by["R-1"].status == "confirmed", (by["R-1"].status, by["R-1"].features[0][1])
    assert np.hypot(*by["R-1"].offset) == 0.0
    assert by["R-2"].status == "absent", (by["R-2"].status, by["R-2"].features[0][1])
    assert by["C-1"].status == "confirmed" and by["C-2"].status == "confirmed"


def test_displaced_columns_get_their_2d_offset() -> None:
    # R-1 is seen from the corridor side only; 0.2 m is as large as its radius
    by = _by_id(WorldConfig(displaced=(Displacement("R-1", 0.2), Displacement("C-1", 0.15))))
    assert by["R-1"].status == "displaced" and by["C-1"].status == "displaced"
    assert by["R-1"].offset == pytest.approx([-0.2, 0.0], abs=0.03)  # moved towards the wall
    assert by["C-1"].offset == pytest.approx([0.0, -0.15], abs=0.03)  # into the outer wall
    assert by["R-2"].status == "confirmed" and by["C-2"].status == "confirmed"
