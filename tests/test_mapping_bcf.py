"""``bimloc compare --bcf``: the findings of a comparison on a simulated ring corridor (one wall
displaced 25 cm, a glass wall the LiDAR sees through so it is absent, a box of clutter), read
back with bcf-client and validated against buildingSMART's BCF-XML schemas (tests/data)."""

from __future__ import annotations

import io
import math
import zipfile
from pathlib import Path

import numpy as np
import pyoxigraph as ox
import pytest
from test_mapping_cli import STOREY, map_quads
from typer.testing import CliRunner

from bimloc import ontology
from bimloc.cli import app
from bimloc.core.errors import BimlocError
from bimloc.mapping.bcf import export_bcf, write_bcf
from bimloc.mapping.bcf_topics import Judged, element_topic_guid
from bimloc.mapping.config import MappingConfig
from bimloc.mapping.run import CompareRun, compare_recording
from bimloc.query.store import EmbeddedStore
from bimloc.sim.bag import write_bag
from bimloc.sim.config import Displacement, LidarConfig, SimConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.scenario import simulate
from bimloc.sim.synthetic import ring_corridor

XSD = Path(__file__).parent / "data" / "bcf-xsd"
# the storey's frame in the IFC world: origin (100, 50, 3) m, turned 30 degrees
WORLD = (100.0, 50.0, 3.0, math.radians(30.0))


def _storey_placement() -> list[ox.Quad]:
    g, s, d = (
        ox.NamedNode(ontology.map_graph("ring")),
        ox.NamedNode(STOREY),
        ox.NamedNode(ontology.XSD + "double"),
    )
    vals = {ontology.WORLD_X: WORLD[0], ontology.WORLD_Y: WORLD[1], ontology.ELEVATION: WORLD[2]}
    vals |= {ontology.WORLD_YAW: WORLD[3], ontology.CUT_HEIGHT: 0.3}
    return [ox.Quad(s, ox.NamedNode(p), ox.Literal(repr(v), datatype=d), g) for p, v in vals.items()]


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory):
    d = tmp_path_factory.mktemp("bcf")
    feats = ring_corridor(width=14, depth=10, glass=("I-N",))
    cfg = SimConfig(
        world=WorldConfig(displaced=(Displacement("I-S", 0.25),), clutter=1),
        trajectory=TrajectoryConfig(length=30),
        lidar=LidarConfig(beams=360, rate=10),
    )
    sim = simulate(feats, cfg, seed=5)
    bag = write_bag(sim, d / "run.bag")
    store = EmbeddedStore(d / "store")
    store.add_quads(map_quads(feats) + _storey_placement())
    store.close()
    run = compare_recording(
        bag, str(d / "store"), "Ring", tuple(sim.truth[0]), d / "r.json", MappingConfig(), comparison_id="b1"
    )
    return d, bag, sim.truth[0], run


def _load(path: Path):
    import bcf.bcfxml

    return bcf.bcfxml.load(path)


def _expected(run) -> dict[str, str]:
    return {
        element_topic_guid(e["global_id"]): e["global_id"]
        for e in run.report["elements"]
        if e["status"] in ("displaced", "absent")
    }


def _selection(th) -> list[str]:
    """The selected components: the synthetic ring's ids are not IFC GlobalIds, so the writer
    gives them as AuthoringToolId (an IfcGuid must be 22 characters of IFC's base 64)."""
    (vp,) = th.viewpoints.values()
    sel = vp.visualization_info.components.selection
    return [c.ifc_guid or c.authoring_tool_id for c in sel.component]


def test_every_finding_is_a_topic_with_its_evidence(compared, tmp_path) -> None:
    d, _, _, run = compared
    by = {e["global_id"]: e for e in run.report["elements"]}
    assert by["I-S"]["status"] == "displaced" and by["I-N"]["status"] == "absent"  # the scenario's
    out = tmp_path / "f.bcf"
    s = export_bcf(run, str(d / "store"), out)
    expected = _expected(run)
    n_unmodelled = len(run.report["unmodelled"])
    assert s.created == len(expected) + n_unmodelled and s.updated == 0
    bcf = _load(out)
    assert bcf.version.version_id == "3.0"
    topics = bcf.topics
    assert len(topics) == len(expected) + n_unmodelled
    for guid, gid in expected.items():
        th = topics[guid]
        assert _selection(th) == [gid]
        t = th.topic
        assert run.report["comparison"] in t.reference_links.reference_link
        assert t.topic_type == ("Displaced element" if by[gid]["status"] == "displaced" else "Absent element")
        (vp,) = th.viewpoints.values()
        assert vp.snapshot[:8] == b"\x89PNG\r\n\x1a\n"
    t = topics[element_topic_guid("I-S")].topic
    assert f"{by['I-S']['offset_m']:.3f} m" in t.description and "25 cm" in t.title


def test_viewpoint_is_above_the_element_in_world_coordinates(compared, tmp_path) -> None:
    """By hand: the camera sits above the middle of the displaced wall's faces (storey frame),
    turned and moved into the world by the storey's placement, and looks straight down."""
    d, _, _, run = compared
    out = tmp_path / "v.bcf"
    export_bcf(run, str(d / "store"), out)
    bcf = _load(out)  # kept: bcf-client reads topics lazily from the open file
    th = bcf.topics[element_topic_guid("I-S")]
    (vp,) = th.viewpoints.values()
    cam = vp.visualization_info.orthogonal_camera
    store = EmbeddedStore(d / "store", read_only=True)
    try:
        from bimloc.query.map import storey_features

        faces = [f.geometry for f in storey_features(store, "Ring") if f.global_id == "I-S"]
    finally:
        store.close()
    xs = np.concatenate([np.asarray(f.coords)[:, 0] for f in faces])
    ys = np.concatenate([np.asarray(f.coords)[:, 1] for f in faces])
    cx, cy = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
    c, s = math.cos(WORLD[3]), math.sin(WORLD[3])
    want = (WORLD[0] + c * cx - s * cy, WORLD[1] + s * cx + c * cy)
    got = cam.camera_view_point
    assert math.hypot(got.x - want[0], got.y - want[1]) < 0.01
    assert got.z > WORLD[2] + 1.0 and cam.camera_direction.z == -1.0
    assert (cam.camera_up_vector.x, cam.camera_up_vector.y) == pytest.approx((-s, c))
    (plane,) = vp.visualization_info.clipping_planes.clipping_plane
    assert WORLD[2] < plane.location.z < got.z and plane.direction.z == 1.0


def test_rerun_updates_the_same_topics_and_keeps_others(compared, tmp_path) -> None:
    d, _, _, run = compared
    out = tmp_path / "again.bcf"
    export_bcf(run, str(d / "store"), out)
    first = _load(out)
    guids = set(first.topics)
    assert set(_expected(run)) <= guids
    # someone else's topic in the same file, which a re-run must leave alone
    mine = first.add_topic("Check the door", "by hand", "someone", "Issue", "Open").guid
    first.save(tmp_path / "edited.bcf")
    first.close()
    (tmp_path / "edited.bcf").replace(out)
    later = CompareRun({**run.report, "comparison": run.report["comparison"] + "-later"}, run.result)
    s = export_bcf(later, str(d / "store"), out)
    assert s.created == 0 and s.updated == len(guids) and s.topics == len(guids) + 1
    again = _load(out)
    assert set(again.topics) == guids | {mine}  # same GUIDs, none duplicated
    assert again.topics[mine].topic.title == "Check the door"
    for guid in guids:
        comments = [c.comment for c in again.topics[guid].comments]
        assert len(comments) == 2 and comments[1].startswith(later.report["comparison"]), comments
        assert len(again.topics[guid].viewpoints) == 1
    # the same comparison written twice adds no second comment
    export_bcf(later, str(d / "store"), out)
    twice = _load(out)
    assert [len(t.comments) for t in twice.topics.values()].count(2) == len(guids)


def test_compare_cli_writes_the_bcf(compared, tmp_path) -> None:
    d, bag, start, run = compared
    out = tmp_path / "cli.bcf"
    args = ["compare", str(bag), "--store", str(d / "store"), "--storey", "Ring", "--bcf", str(out)]
    args += ["--initial-pose", *map(str, start), "--report", str(tmp_path / "r.json"), "--id", "c1"]
    res = CliRunner().invoke(app, [*args, "--bcf-version", "9"])
    assert res.exit_code != 0 and "choose 3.0 or 2.1" in str(res.exception)
    assert not (tmp_path / "r.json").exists()  # refused before comparing
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert f"BCF 3.0 {out}: {len(_expected(run)) + len(run.report['unmodelled'])} topics new" in res.output
    written = _load(out)
    assert set(written.topics) >= set(_expected(run))


def test_confirmed_later_resolves_the_topic(compared, tmp_path) -> None:
    d, _, _, run = compared
    out = tmp_path / "r.bcf"
    export_bcf(run, str(d / "store"), out)
    guid = element_topic_guid("I-S")
    s = write_bcf(out, [], [Judged(guid, "confirmed", "IfcWall I-S confirmed.")], "urn:later")
    assert s.resolved == 1
    bcf = _load(out)
    assert bcf.topics[guid].topic.topic_status == "Resolved"


@pytest.mark.parametrize("version", ["3.0", "2.1"])
def test_files_validate_against_the_buildingsmart_schemas(compared, tmp_path, version) -> None:
    from lxml import etree

    d, _, _, run = compared
    out = tmp_path / f"x{version}.bcf"
    export_bcf(run, str(d / "store"), out, version=version)
    assert _load(out).version.version_id == version
    schemas = {
        name: etree.XMLSchema(etree.parse(str(XSD / version / f"{name}.xsd")))
        for name in ("markup", "visinfo", "project", "version", "extensions")
        if (XSD / version / f"{name}.xsd").exists()
    }
    kind = {
        ".bcf": "markup",
        ".bcfv": "visinfo",
        ".bcfp": "project",
        ".version": "version",
        ".xml": "extensions",
    }
    checked: dict[str, int] = {}
    with zipfile.ZipFile(out) as z:
        for name in z.namelist():
            suffix = Path(name).suffix
            if name.endswith("/") or suffix == ".png":
                continue
            schema = schemas[kind[suffix]]
            doc = etree.parse(io.BytesIO(z.read(name)))
            assert schema.validate(doc), (name, str(schema.error_log)[:1000])
            checked[kind[suffix]] = checked.get(kind[suffix], 0) + 1
    n = len(_expected(run)) + len(run.report["unmodelled"])
    assert checked["markup"] == n and checked["visinfo"] == n and checked["version"] == 1
    assert checked["project"] == 1 and checked.get("extensions", 0) == (version == "3.0")


def test_bad_files_are_one_line_errors(compared, tmp_path) -> None:
    d, _, _, run = compared
    out = tmp_path / "old.bcf"
    export_bcf(run, str(d / "store"), out, version="2.1")
    with pytest.raises(BimlocError, match=r"BCF 2\.1, not 3\.0"):
        export_bcf(run, str(d / "store"), out, version="3.0")
    junk = tmp_path / "junk.bcf"
    junk.write_bytes(b"not a zip")
    with pytest.raises(BimlocError, match="not a BCF file"):
        export_bcf(run, str(d / "store"), junk)
    assert junk.read_bytes() == b"not a zip"
    with pytest.raises(BimlocError, match=r"choose 3\.0 or 2\.1"):
        export_bcf(run, str(d / "store"), tmp_path / "v.bcf", version="4.0")
