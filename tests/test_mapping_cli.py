"""``bimloc compare`` end to end: a simulated ROS1 bag, a store holding the storey's map, the
JSON report, the comparison graph with PROV and its catalog marker, and ``--apply``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyoxigraph as ox
import pytest
from typer.testing import CliRunner

from bimloc import ontology
from bimloc.cli import app
from bimloc.core.tum import write_tum
from bimloc.query.features import MapFeature
from bimloc.query.map import storey_features
from bimloc.query.store import EmbeddedStore
from bimloc.sim.bag import write_bag
from bimloc.sim.config import Displacement, LidarConfig, SimConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.scenario import simulate
from bimloc.sim.synthetic import ring_corridor

STOREY, CRS = ontology.model_base("ring") + "IfcBuildingStorey_1", ontology.storey_crs("ring", 1)
N = ox.NamedNode


def map_quads(features: list[MapFeature]) -> list[ox.Quad]:
    """The storey's robot map as ARCHITECTURE.md's schema has it (what ingest would write)."""
    g, a = N(ontology.map_graph("ring")), N(ontology.RDF + "type")
    t = [
        (N(STOREY), a, N(ontology.BOT + "Storey")),
        (N(STOREY), N(ontology.RDFS + "label"), ox.Literal("Ring")),
        (N(STOREY), N(ontology.STOREY_CRS), N(CRS)),
    ]
    for f in features:
        el, fe, geom = N(f.element), N(f.iri), N(f.iri + "/geom")
        t += [
            (el, a, N(ontology.BOT + "Element")),
            (el, N(ontology.GLOBAL_ID), ox.Literal(f.global_id)),
            (el, N(ontology.IFC_CLASS), ox.Literal(f.ifc_class)),
            (el, N(ontology.IS_GLASS), ox.Literal(f.glass)),
            (el, N(ontology.REPRESENTED_BY), fe),
            (fe, a, N(ontology.OBJECT_FEATURE_REPRESENTATION)),
            (fe, a, N(ontology.FEATURE_KINDS[f.kind])),
            (fe, N(ontology.REPRESENTS), el),
            (fe, N(ontology.IN_STOREY), N(STOREY)),
            (fe, N(ontology.PERCEIVABLE_BY), N(ontology.LIDAR2D)),
            (fe, N(ontology.HAS_GEOMETRY), geom),
            (
                geom,
                N(ontology.AS_WKT),
                ox.Literal(ontology.wkt(CRS, f.geometry.wkt), datatype=N(ontology.WKT_LITERAL)),
            ),
        ]
    return [ox.Quad(s, p, o, g) for s, p, o in t]


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, np.ndarray]:
    d = tmp_path_factory.mktemp("cmp")
    feats = ring_corridor(width=14, depth=10, glass=("I-N",))
    cfg = SimConfig(
        world=WorldConfig(displaced=(Displacement("I-S", 0.25),)),
        trajectory=TrajectoryConfig(length=30),
        lidar=LidarConfig(beams=360, rate=10),
    )
    run = simulate(feats, cfg, seed=5)
    bag = write_bag(run, d / "run.bag")
    # the localizer's trajectory for the cross-check: here the truth, 25 cm off for 3 s
    loc = run.truth.copy()
    loc[(run.times > run.times[0] + 20) & (run.times < run.times[0] + 23), 1] += 0.25
    write_tum(d / "loc.tum", run.times, loc)
    store = EmbeddedStore(d / "store")
    store.add_quads(map_quads(feats))
    store.close()
    return bag, d, run.truth[0]


def test_compare_writes_report_graph_and_applies(setup) -> None:
    bag, d, start = setup
    args = ["compare", str(bag), "--store", str(d / "store"), "--storey", "Ring", "--id", "t1"]
    args += ["--initial-pose", *map(str, start), "--report", str(d / "r.json"), "--plot", str(d / "p.png")]
    res = CliRunner().invoke(app, [*args, "--apply", "--agent", "tester", "--localized", str(d / "loc.tum")])
    assert res.exit_code == 0, res.output
    rep = json.loads((d / "r.json").read_text())
    cc = rep["cross_check"]
    assert len(cc["stretches"]) == 1 and cc["stretches"][0]["judged_wrong"] == "localizer"
    assert cc["slam_judged_wrong"] == 0 and 5 <= cc["keyframes_disagreeing"] <= 20
    assert "SLAM vs localizer" in res.output and rep["self_check"]["weak_alignment"] is None
    by = {e["global_id"]: e for e in rep["elements"]}
    assert len(by) == 10 and by["I-N"]["status"] == "absent" and by["I-S"]["status"] == "displaced"
    assert by["I-S"]["offset_m"] == pytest.approx(0.25, abs=0.03)
    assert {"global_id", "ifc_class", "status", "offset_m", "coverage"} <= set(by["W-S"])
    assert (d / "p.png").stat().st_size > 10_000
    store = EmbeddedStore(d / "store")
    try:
        q = (
            ontology.sparql_prefixes()
            + "SELECT * WHERE { GRAPH ?g { ?d blc:globalId ?gid ; blc:status ?st } }"
        )
        got = {
            r["gid"].value: r["st"].value for r in store.select(q, {"g": N(ontology.comparison_graph("t1"))})
        }
        assert got["I-N"] == ontology.ABSENT and got["I-S"] == ontology.DISPLACED and len(got) == 10
        ask = (
            ontology.sparql_prefixes()
            + "SELECT * { GRAPH ?g { ?c a blc:Comparison ; prov:used ?bag } GRAPH ?cat { ?c blc:complete true } }"
        )
        assert store.select(
            ask,
            {
                "g": N(ontology.comparison_graph("t1")),
                "cat": N(ontology.CATALOG_GRAPH),
                "bag": N(bag.resolve().as_uri()),
            },
        )
        off = {f.iri for f in storey_features(store, "Ring") if not f.perceivable}
        assert off == {f"{'urn:bimloc:synthetic:'}face/I-N/L", "urn:bimloc:synthetic:face/I-N/R"}
        assert set(rep["applied"]["features"]) == off
    finally:
        store.close()


def test_bad_bag_is_one_line_error(tmp_path: Path) -> None:
    bad = tmp_path / "x.bag"
    bad.write_bytes(b"#ROSBAG V2.0\nnot really")
    bimloc = str(Path(sys.executable).parent / "bimloc")
    args = [
        "compare",
        str(bad),
        "--store",
        str(tmp_path / "s"),
        "--storey",
        "Ring",
        "--initial-pose",
        "0",
        "0",
        "0",
    ]
    r = subprocess.run(
        [bimloc, *args, "--report", str(tmp_path / "r.json")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "x.bag" in r.stderr, r.stderr
    assert not (tmp_path / "r.json").exists()


def _graph_sizes(path: Path, *graphs: str) -> list[int]:
    store = EmbeddedStore(path)
    try:
        q = "SELECT ?g (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } } GROUP BY ?g"
        rows = [store.select(q, {"g": N(g)}) for g in graphs]
        return [int(r[0]["n"].value) if r else 0 for r in rows]
    finally:
        store.close()


def test_apply_refuses_a_weak_alignment(setup) -> None:
    """An initial pose 1.8 m and 17 degrees off: the map cannot be tied to the model, so the
    comparison judges nothing, and --apply refuses in one line with nothing written."""
    bag, d, start = setup
    off = start + np.array([1.5, 1.0, 0.3])
    bimloc = str(Path(sys.executable).parent / "bimloc")
    args = [bimloc, "compare", str(bag), "--store", str(d / "store"), "--storey", "Ring", "--id", "weak"]
    args += ["--initial-pose", *map(str, off), "--report", str(d / "weak.json"), "--apply"]
    graphs = (
        ontology.comparison_graph("weak"),
        ontology.TOGGLE_GRAPH,
        ontology.CATALOG_GRAPH,
        ontology.map_graph("ring"),
    )
    before = _graph_sizes(d / "store", *graphs)
    r = subprocess.run(args, capture_output=True, text=True, check=False)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "--apply refused" in r.stderr and "alignment inlier ratio" in r.stderr, r.stderr
    assert not (d / "weak.json").exists()
    assert _graph_sizes(d / "store", *graphs) == before and before[0] == 0
    # without --apply the same comparison is reported, every element unobserved with the reason
    r = subprocess.run(args[:-1], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    rep = json.loads((d / "weak.json").read_text())
    assert {e["status"] for e in rep["elements"]} == {"unobserved"}
    assert "inlier ratio" in rep["self_check"]["weak_alignment"] and rep["proposed_disable"] == []
    assert all("inlier ratio" in e["reason"] for e in rep["elements"])
