"""The robot map of the example building (examples/building.ifc): runs anywhere. The building
is in millimetres and rotated 30 degrees and translated relative to the site, so a map that comes
out axis-aligned in metres has resolved the placement chain and the unit."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
from rdflib import Graph, Literal, URIRef
from test_ingest_map_checks import (
    axis_by_hand,
    check_columns,
    check_corners,
    door_gap_report,
    placement_by_hand,
    two_sided_report,
)

from bimloc import ontology
from bimloc.ingest.robotmap import build_map
from bimloc.ontology.shacl import validate

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "building.ifc"
RDF_TYPE = URIRef(ontology.RDF + "type")


@pytest.fixture(scope="module")
def model():
    import ifcopenshell

    f = ifcopenshell.open(str(EXAMPLE))
    return f, build_map(f, "building")


@pytest.fixture(scope="module")
def graph(model) -> Graph:
    return Graph().parse(data=model[1].ntriples, format="nt")


def storey(result, label):
    return next(sm for sm in result.storeys if sm.storey.label == label)


def named(sm, name):
    return next(i for i, e in enumerate(sm.elements) if e.entity.Name == name)


def test_generator_is_deterministic_and_matches_committed_file(tmp_path):
    out = tmp_path / "b.ifc"
    subprocess.run(
        [sys.executable, str(REPO / "examples" / "building.py"), "-o", str(out)],
        check=True,
        capture_output=True,
    )
    assert out.read_bytes() == EXAMPLE.read_bytes()


def test_storey_frames_resolve_rotated_building_in_mm(model):
    f, result = model
    assert [s.storey.label for s in result.storeys] == ["Level 0", "Level 1"]
    for sm, z in zip(result.storeys, (0.0, 3.5), strict=True):
        m = sm.storey.matrix
        assert m[:3, 3] == pytest.approx([120.0, 45.0, z])
        assert math.degrees(math.atan2(m[1, 0], m[0, 0])) == pytest.approx(30.0)
        by_hand = placement_by_hand(f.by_id(sm.storey.step_id).ObjectPlacement, 0.001)
        assert np.allclose(by_hand, m)
    sm = storey(result, "Level 1")
    south = named(sm, "Outer S")
    axis = axis_by_hand(sm.elements[south].entity, sm.storey.matrix, 0.001)
    assert axis == pytest.approx(np.array([[0.0, 0.0], [30.0, 0.0]]), abs=1e-9)
    # the south wall's outer face, split by the entrance door at x = 4.5..5.5
    outer = sorted(
        tuple(map(tuple, np.round(f.coords, 4))) for f in sm.faces if f.owner == south and f.coords[0][1] < 0
    )
    assert outer == [((-0.15, -0.15), (4.5, -0.15)), ((5.5, -0.15), (30.15, -0.15))]


def test_map_is_shacl_valid(model):
    ok, report = validate(model[1].ntriples)
    assert ok, report


def test_walls_two_sided_and_thickness_apart(model):
    for sm in model[1].storeys:
        checked, good, problems = two_sided_report(sm)
        assert checked == 17 and good == checked, problems


def test_shared_corners_realise_ifc_connections(model):
    _f, result = model
    for sm in result.storeys:
        check_corners(sm)
        realised = {rel for c in sm.corners for rel in c.connections}
        # the curtain wall is thinner than the walls it sits between: a step, not a corner
        assert len(realised) == 22
        corner = next(c for c in sm.corners if np.allclose(c.point, (30.15, -0.15)))
        names = {sm.elements[o].entity.Name for o in corner.owners}
        assert names == {"Outer S", "Outer E1"} and not corner.collinear and len(corner.connections) == 1
        inner = next(c for c in sm.corners if np.allclose(c.point, (29.85, 0.15)))
        assert {sm.elements[o].entity.Name for o in inner.owners} == {"Outer S", "Outer E1"}


def test_door_gaps_split_faces(model):
    f, result = model
    for sm in result.storeys:
        doors = [
            d
            for d in f.by_type("IfcDoor")
            if d.ContainedInStructure[0].RelatingStructure.id() == sm.storey.step_id
        ]
        checked, good, problems = door_gap_report(sm, doors)
        assert checked == 9 and good == 9, problems


def test_columns_closed_polygons_from_profiles(model):
    for sm in model[1].storeys:
        check_columns(sm)
        by_name = {sm.elements[c.element].entity.Name: c for c in sm.columns}
        assert {c.source for c in sm.columns} == {"profile"}
        assert by_name["Column R1"].polygon.area == pytest.approx(0.16, rel=1e-6)
        assert by_name["Column R1"].polygon.centroid.coords[0] == pytest.approx((15.0, 0.5))
        assert by_name["Column C1"].polygon.area == pytest.approx(math.pi * 0.04, rel=0.01)


def test_min_face_length_from_widest_door(graph):
    values = [float(o) for o in graph.objects(None, URIRef(ontology.MIN_FACE_LENGTH))]
    assert values == [pytest.approx(1.2)] * 2  # widest door 1.0 m + 0.2 m margin


def test_curtain_wall_is_glass_and_not_perceivable(graph):
    glass = set(graph.subjects(URIRef(ontology.IS_GLASS), Literal(True)))
    assert len(glass) == 2 and all("IfcCurtainWall_" in str(g) for g in glass)
    for wall in glass:
        feats = list(graph.objects(wall, URIRef(ontology.REPRESENTED_BY)))
        assert feats
        for feat in feats:
            assert (feat, URIRef(ontology.PERCEIVABLE_BY), URIRef(ontology.LIDAR2D)) not in graph
    walls = set(graph.subjects(RDF_TYPE, URIRef(ontology.BOT + "Element"))) - glass
    faces = [x for w in walls for x in graph.objects(w, URIRef(ontology.REPRESENTED_BY))]
    assert all(
        (x, URIRef(ontology.PERCEIVABLE_BY), URIRef(ontology.LIDAR2D)) in graph
        for x in faces
        if "/face/" in str(x)
    )


def test_map_links_into_ifcowl_iris_and_spaces(model, graph):
    f, _ = model
    wall = f.by_type("IfcWall")[0]
    iri = URIRef(f"{ontology.model_base('building')}IfcWall_{wall.id()}")
    assert (iri, URIRef(ontology.GLOBAL_ID), Literal(wall.GlobalId)) in graph
    corridor = next(s for s in f.by_type("IfcSpace") if s.LongName == "Corridor")
    space = URIRef(f"{ontology.model_base('building')}IfcSpace_{corridor.id()}")
    adjacent = set(graph.objects(space, URIRef(ontology.BOT + "adjacentElement")))
    assert len(adjacent) == 10  # the outer walls, the curtain wall and the inner block


def test_rules_are_data(tmp_path, model):
    f, _ = model
    rules = (ontology.data_file("rules.ttl")).read_text()
    rules = rules.replace(
        "blc:featureKind blc:ColumnFeature ;\n    blc:perceivedBy blc:lidar2d .",
        "blc:featureKind blc:ColumnFeature .",
    )
    rules = rules.replace("blc:mountingHeight 0.3", "blc:mountingHeight 2.5")
    path = tmp_path / "rules.ttl"
    path.write_text(rules)
    result = build_map(f, "building", rules_path=str(path))
    g = Graph().parse(data=result.ntriples, format="nt")
    cols = list(g.subjects(RDF_TYPE, URIRef(ontology.COLUMN)))
    assert len(cols) == 8 and not any((c, URIRef(ontology.PERCEIVABLE_BY), None) in g for c in cols)
    # at 2.5 m the doors (2.1 m high) no longer cut the walls: fewer, longer faces
    assert result.summary["features"]["wall_face"] < 132
    assert {sm.cut_height for sm in result.storeys} == {2.5}


def test_bad_rules_file_is_a_user_error(tmp_path, model):
    from bimloc.core.errors import BimlocError

    bad = tmp_path / "bad.ttl"
    bad.write_text("this is not turtle")
    with pytest.raises(BimlocError, match="not valid Turtle"):
        build_map(model[0], "building", rules_path=str(bad))


def test_faces_keep_material_on_the_left(model):
    sm = storey(model[1], "Level 0")
    for o in sm.outlines:
        for f in (f for f in sm.faces if f.owner == o.index):
            a, b = f.coords[0], f.coords[1]
            mid, d = (a + b) / 2, (b - a) / np.linalg.norm(b - a)
            left = shapely.Point(mid + 0.02 * np.array([-d[1], d[0]]))
            assert o.polygon.buffer(0.001).contains(left) or any(
                x.polygon.contains(left) for x in sm.outlines
            ), sm.iris[o.index]
