"""Associations become RDF with PROV; explain answers from the graph; the run is complete last."""

from __future__ import annotations

import numpy as np
import pyoxigraph as ox
import pytest
from test_localizer_synth import BEAMS, room, scan

from bimloc import ontology
from bimloc.core.bag import Scan, Sensor, mount_from_pose
from bimloc.core.errors import BimlocError
from bimloc.localizer.explain import explain
from bimloc.localizer.pipeline import Localizer
from bimloc.localizer.writeback import RunWriter
from bimloc.query.store import EmbeddedStore


def test_run_is_written_with_prov_and_explained(tmp_path) -> None:
    store = EmbeddedStore(None)
    feats = room()
    sensor = Sensor(mount_from_pose(0, 0, 0), BEAMS[0], BEAMS[-1], 0.05, 30.0)
    writer = RunWriter(store, "t1", tmp_path / "x.bag", "urn:storey", {"a": 1}, batch=50)
    loc = Localizer(
        lambda x, y, r: feats, sensor, np.array([2.0, 3.0, 0.0]), 0.9, on_keyframe_done=writer.keyframe
    )
    for i, x in enumerate(np.linspace(2.0, 4.0, 21)):
        pose = np.array([x, 3.0, 0.0])
        loc.step(Scan(i, 100.0 + i, scan(feats, pose, sigma=0.005, seed=i), BEAMS, pose))
    assert explain(store, "t1")["complete"] is False  # not finished: incomplete
    loc.finish()
    writer.finish({"poses": 21})
    report = explain(store, "t1")
    assert report["complete"] is True
    used = {e["global_id"]: e for e in report["elements"]}
    assert {"Gs", "Gn", "Ge"} <= set(used)  # the three walls in view
    assert all(e["inliers"] <= e["associations"] for e in used.values())
    assert used["Ge"]["mean_residual"] < 3.0
    n = store.select(
        ontology.sparql_prefixes()
        + "SELECT (COUNT(?a) AS ?n) WHERE { GRAPH ?g { ?a a blc:Association ; prov:wasGeneratedBy ?r } }",
    )
    assert int(n[0]["n"].value) == writer.count > 0
    early = explain(store, "t1", at=105.0)
    assert sum(e["associations"] for e in early["elements"]) < writer.count
    with pytest.raises(BimlocError, match="already exists"):
        RunWriter(store, "t1", tmp_path / "x.bag", "urn:storey", {})
    assert isinstance(ox.NamedNode(ontology.run_graph("t1")), ox.NamedNode)

    from types import SimpleNamespace

    from bimloc.localizer.plot import plot_run

    png = tmp_path / "run.png"
    poses = np.array([d.pose for d in loc.detections])
    plot_run(png, feats, SimpleNamespace(detections=loc.detections, poses=poses), truth=poses)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
