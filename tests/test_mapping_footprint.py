"""Round columns are judged as one closed footprint (issue 6): a small round column beside a wall
was reported ``absent`` because its ~8 cm outline edges were judged one by one and the free
cells just outside an edge (beams grazing past) counted as beams crossing it."""

from __future__ import annotations

import numpy as np
from shapely.geometry import Point

from bimloc.mapping.pipeline import map_and_compare
from bimloc.mapping.sources import from_sim
from bimloc.query.features import MapFeature
from bimloc.sim.config import LidarConfig, SimConfig, TrajectoryConfig, WorldConfig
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


def test_round_columns_beside_a_wall_confirmed_and_a_missing_one_absent() -> None:
    # 0.45 m between each column and the inner face of the west outer wall (x = 0.1)
    feats = [*ring_corridor(width=14, depth=10), _round("R-1", 0.75, 4.0), _round("R-2", 0.75, 6.5)]
    cfg = SimConfig(
        world=WorldConfig(missing_ids=("R-2",)),
        trajectory=TrajectoryConfig(length=45),
        lidar=LidarConfig(beams=360, rate=10),
    )
    run = simulate(feats, cfg, seed=3)
    mc = map_and_compare(from_sim(run), feats, run.scan_truth[0])
    by = {e.global_id: e for e in mc.comparison.elements}
    assert by["R-1"].status == "confirmed", (by["R-1"].status, by["R-1"].features[0][1])
    assert np.hypot(*by["R-1"].offset) == 0.0
    assert by["R-2"].status == "absent", (by["R-2"].status, by["R-2"].features[0][1])
    assert by["C-1"].status == "confirmed" and by["C-2"].status == "confirmed"
