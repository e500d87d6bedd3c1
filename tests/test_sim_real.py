"""Scenarios on the real IFC models of ../shared/data/ifc: the storey with the most walls of each
model, mapped by ingest, simulated for a short drive. Skipped where the data or ingest is absent."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from conftest import real_model_params

from bimloc.core.errors import BimlocError
from bimloc.sim import SimConfig, simulate
from bimloc.sim.config import TrajectoryConfig, WorldConfig

pytestmark = pytest.mark.slow


def storey_maps(path) -> dict[str, list]:
    """Storey IRI -> map features of a real model, through ingest's map builder and the query
    layer (an in-memory store), as the CLI sees them."""
    from bimloc import ontology
    from bimloc.ingest import robotmap
    from bimloc.ingest.reader import open_ifc
    from bimloc.query.map import storey_features
    from bimloc.query.store import EmbeddedStore

    mid = ontology.slug(path.stem)
    result = robotmap.build_map(open_ifc(path), mid)
    store = EmbeddedStore(None)
    store.replace_graphs({ontology.map_graph(mid): result.ntriples})
    rows = store.select(ontology.sparql_prefixes() + "SELECT ?s WHERE { ?s a bot:Storey }")
    return {r["s"].value: storey_features(store, r["s"].value) for r in rows}


@pytest.mark.parametrize("path", real_model_params())
def test_simulated_scans_fit_the_real_storey(path):
    maps = storey_maps(path)
    walls = {s: sum(f.kind == "wall_face" for f in fs) for s, fs in maps.items()}
    if not walls or max(walls.values()) < 4:
        pytest.skip(f"{path.name}: no storey with walls to drive between ({walls or 'no storeys'})")
    storey = max(walls, key=walls.get)
    cfg = SimConfig(trajectory=TrajectoryConfig(length=20.0), world=WorldConfig(clutter=2))
    try:
        run = simulate(maps[storey], cfg, seed=1)
    except BimlocError as exc:  # a clear refusal is acceptable; a crash is not
        assert "trajectory" in str(exc) or "world" in str(exc)
        pytest.skip(f"{path.name}: {exc}")
    track = shapely.LineString(run.truth[:, :2])
    assert track.distance(run.world.lines()) >= cfg.trajectory.robot_radius
    segs = run.world.lidar_segments
    surfaces = shapely.multilinestrings(np.stack([segs[:, :2], segs[:, 2:]], axis=1))
    pts = np.vstack([run.scan_points(i) for i in range(0, len(run.scan_times), 40)])
    assert len(pts) > 1000
    d = shapely.distance(shapely.points(pts), surfaces)
    assert np.percentile(d, 99.5) < 5 * cfg.lidar.noise_sigma
    assert len(run.scan_times) == pytest.approx((run.times[-1] - run.times[0]) * cfg.lidar.rate, abs=2)
