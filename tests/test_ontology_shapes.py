"""The robot ontology, its perception rules and its SHACL shapes: every term the code names is
declared, the alignments hold, and the shapes reject each kind of broken map (a shape that
accepts everything would let every map "validate")."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from rdflib import OWL, RDF, RDFS, Graph, Literal, URIRef

from bimloc import ontology
from bimloc.ingest.robotmap import build_map
from bimloc.ontology.shacl import validate

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "building.ifc"
TERMS = {
    k: v
    for k, v in vars(ontology).items()
    if k.isupper() and isinstance(v, str) and v.startswith(ontology.BLC) and v != ontology.BLC
}


@pytest.fixture(scope="module")
def onto() -> Graph:
    return Graph().parse(ontology.data_file("bimloc.ttl"), format="turtle")


@pytest.fixture(scope="module")
def example_map() -> bytes:
    import ifcopenshell

    return build_map(ifcopenshell.open(str(EXAMPLE)), "building").ntriples


def test_every_term_in_the_code_is_declared(onto):
    declared = {str(s) for s in onto.subjects(RDF.type, None)}
    missing = sorted(name for name, iri in TERMS.items() if iri not in declared)
    assert not missing, missing


def test_every_blc_term_in_rules_and_shapes_is_declared(onto):
    declared = {str(s) for s in onto.subjects(RDF.type, None)}
    for name in ("rules.ttl", "shapes.ttl"):
        text = ontology.data_file(name).read_text()
        used = {ontology.BLC + t for t in re.findall(r"blc:([A-Za-z_0-9]+)", text)}
        shapes = {ontology.BLC + t for t in re.findall(r"blc:([A-Za-z]+Shape)\b", text)}
        rules = {str(s) for s in Graph().parse(ontology.data_file(name)).subjects(RDF.type, None)}
        assert not (used - declared - shapes - rules), (name, sorted(used - declared - shapes - rules))


@pytest.mark.parametrize(
    ("sub", "sup"),
    [
        (ontology.OBJECT_FEATURE_REPRESENTATION, ontology.GEO + "Feature"),
        (ontology.WALL_FACE, ontology.OBJECT_FEATURE_REPRESENTATION),
        (ontology.CORNER, ontology.OBJECT_FEATURE_REPRESENTATION),
        (ontology.COLUMN, ontology.OBJECT_FEATURE_REPRESENTATION),
        (ontology.LIDAR2D_CLASS, ontology.SOSA + "Sensor"),
        (ontology.LOCALIZATION_RUN, ontology.PROV + "Activity"),
        (ontology.COMPARISON, ontology.PROV + "Activity"),
        (ontology.ASSOCIATION, ontology.PROV + "Entity"),
        (ontology.ELEMENT_DEVIATION, ontology.PROV + "Entity"),
    ],
)
def test_alignments(onto, sub, sup):
    assert (URIRef(sub), RDFS.subClassOf, URIRef(sup)) in onto


def test_paper_names_and_inverse(onto):
    assert (URIRef(ontology.REPRESENTED_BY), OWL.inverseOf, URIRef(ontology.REPRESENTS)) in onto
    assert (URIRef(ontology.PERCEIVABLE_BY), RDFS.range, URIRef(ontology.SENSOR_TYPE)) in onto
    assert (URIRef(ontology.LIDAR2D), URIRef(ontology.MOUNTING_HEIGHT), None) in onto
    statuses = {str(s) for s in onto.subjects(RDF.type, URIRef(ontology.DEVIATION_STATUS))}
    assert statuses == set(ontology.STATUSES.values())


def test_rules_file_says_glass_is_not_lidar_perceivable():
    from bimloc.ingest.robotmap.rules import load_rules

    rules = load_rules()
    assert rules.rules["IfcCurtainWall"].glass and not rules.rules["IfcCurtainWall"].perceived_by
    assert rules.rules["IfcWall"].perceived_by == (ontology.LIDAR2D,)
    assert rules.rules["IfcColumn"].kinds == {ontology.COLUMN}
    assert rules.mounting_height == 0.3 and rules.default_min_face_length == 1.2


def test_example_map_conforms(example_map):
    ok, report = validate(example_map)
    assert ok, report


def _first(g: Graph, kind: str) -> URIRef:
    return sorted(g.subjects(RDF.type, URIRef(kind)))[0]


def _broken(data: bytes, edit) -> tuple[bool, str]:
    g = Graph().parse(data=data, format="nt")
    edit(g)
    return validate(g)


def _geometry(g: Graph, f: URIRef) -> URIRef:
    return next(g.objects(f, URIRef(ontology.HAS_GEOMETRY)))


def _drop_geometry(g: Graph) -> None:
    f = _first(g, ontology.WALL_FACE)
    g.remove((f, URIRef(ontology.HAS_GEOMETRY), None))


def _foreign_crs(g: Graph) -> None:
    geom = _geometry(g, _first(g, ontology.WALL_FACE))
    (wkt,) = g.objects(geom, URIRef(ontology.AS_WKT))
    g.set(
        (
            geom,
            URIRef(ontology.AS_WKT),
            Literal(str(wkt).replace("/storey/", "/storey/9"), datatype=URIRef(ontology.WKT_LITERAL)),
        )
    )


def _face_as_point(g: Graph) -> None:
    geom = _geometry(g, _first(g, ontology.WALL_FACE))
    (wkt,) = g.objects(geom, URIRef(ontology.AS_WKT))
    crs = str(wkt).split(">")[0] + ">"
    g.set(
        (geom, URIRef(ontology.AS_WKT), Literal(f"{crs} POINT (0 0)", datatype=URIRef(ontology.WKT_LITERAL)))
    )


def _lonely_corner(g: Graph) -> None:
    c = _first(g, ontology.CORNER)
    el = sorted(g.objects(c, URIRef(ontology.REPRESENTS)))[0]
    g.remove((c, URIRef(ontology.REPRESENTS), el))
    g.remove((el, URIRef(ontology.REPRESENTED_BY), c))


def _no_global_id(g: Graph) -> None:
    el = next(g.objects(_first(g, ontology.COLUMN), URIRef(ontology.REPRESENTS)))
    g.remove((el, URIRef(ontology.GLOBAL_ID), None))


def _one_way_link(g: Graph) -> None:
    f = _first(g, ontology.COLUMN)
    el = next(g.objects(f, URIRef(ontology.REPRESENTS)))
    g.remove((el, URIRef(ontology.REPRESENTED_BY), f))


def _storey_without_crs(g: Graph) -> None:
    s = _first(g, ontology.BOT + "Storey")
    g.remove((s, URIRef(ontology.STOREY_CRS), None))


def _bad_min_face_length(g: Graph) -> None:
    s = _first(g, ontology.BOT + "Storey")
    g.set((s, URIRef(ontology.MIN_FACE_LENGTH), Literal(0.0)))


def _sheared_map_transform(g: Graph) -> None:
    t = _first(g, ontology.MAP_TRANSFORM_CLASS)
    g.set((t, URIRef(ontology.MAP_X_ABSCISSA), Literal(2.0)))


def _map_transform_of_nothing(g: Graph) -> None:
    g.remove((None, URIRef(ontology.MAP_TRANSFORM), _first(g, ontology.MAP_TRANSFORM_CLASS)))


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        (_sheared_map_transform, "not a unit vector"),
        (_map_transform_of_nothing, "blc:mapTransform"),
        (_drop_geometry, "Less than 1 values on"),
        (_foreign_crs, "without the storey's CRS"),
        (_face_as_point, "does not match pattern '^<[^>]+> LINESTRING"),
        (_lonely_corner, "Less than 2 values"),
        (_no_global_id, "blc:globalId"),
        (_one_way_link, "EqualsConstraintComponent"),
        (_storey_without_crs, "blc:crs"),
        (_bad_min_face_length, "MinExclusiveConstraintComponent"),
    ],
)
def test_shapes_reject_broken_maps(example_map, edit, says):
    ok, report = _broken(example_map, edit)
    assert not ok
    assert says in report, report[:2000]
