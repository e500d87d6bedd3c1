"""GeoSPARQL functions against shapely, literal parsing with CRS prefixes, result comparison."""

from __future__ import annotations

import math

import pyoxigraph as ox
import pytest
import shapely
from conftest import shared

from bimloc.ontology import GEO, GEOF, UOM, XSD
from bimloc.query.geosparql import GeoSparqlStore, functions, parse_term, parse_wkt
from bimloc.query.geosparql.compare import same_solutions, same_term
from bimloc.query.geosparql.units import geodesic_m
from bimloc.query.geosparql.wkt import CRS84, GML_LITERAL, WKT_LITERAL
from bimloc.query.store import EmbeddedStore

LOCAL = "https://w3id.org/bimloc/crs/unit/storey/1"
FN = {k.value.removeprefix(GEOF): v for k, v in functions().items()}
A = "POLYGON ((0 0, 4 0, 4 4, 0 4, 0 0))"
B = "POLYGON ((2 2, 6 2, 6 6, 2 6, 2 2))"
SHAPES = {
    "A": A,
    "B": B,
    "inner": "POLYGON ((1 1, 2 1, 2 2, 1 2, 1 1))",
    "edge": "POLYGON ((4 0, 5 0, 5 1, 4 1, 4 0))",
    "line": "LINESTRING (-1 2, 5 2)",
    "pt": "POINT (9 9)",
}


def lit(wkt: str, crs: str | None = LOCAL) -> ox.Literal:
    return ox.Literal(f"<{crs}> {wkt}" if crs else wkt, datatype=ox.NamedNode(WKT_LITERAL))


def truth(t: ox.Literal | None) -> bool | None:
    return None if t is None else t.value == "true"


@pytest.mark.parametrize("a", SHAPES)
@pytest.mark.parametrize("b", SHAPES)
def test_simple_feature_relations_match_shapely(a: str, b: str) -> None:
    ga, gb = shapely.from_wkt(SHAPES[a]), shapely.from_wkt(SHAPES[b])
    la, lb = lit(SHAPES[a]), lit(SHAPES[b])
    for name, ref in [
        ("sfEquals", shapely.equals),
        ("sfDisjoint", shapely.disjoint),
        ("sfIntersects", shapely.intersects),
        ("sfTouches", shapely.touches),
        ("sfWithin", shapely.within),
        ("sfContains", shapely.contains),
        ("sfOverlaps", shapely.overlaps),
        ("sfCrosses", shapely.crosses),
    ]:
        assert truth(FN[name](la, lb)) == bool(ref(ga, gb)), (name, a, b)
    # Egenhofer and RCC8 have their own DE-9IM patterns (GeoSPARQL 1.0 tables 6, 7)
    assert truth(FN["ehEquals"](la, lb)) == bool(shapely.equals(ga, gb))
    assert truth(FN["rcc8dc"](la, lb)) == bool(shapely.relate_pattern(ga, gb, "FFTFFTTTT"))
    assert truth(FN["relate"](la, lb, ox.Literal("T*****FF*"))) == bool(shapely.contains(ga, gb))


def test_egenhofer_and_rcc8_on_known_configurations() -> None:
    a, inner, edge, b = lit(A), lit(SHAPES["inner"]), lit(SHAPES["edge"]), lit(B)
    assert truth(FN["ehInside"](inner, a)) and truth(FN["rcc8ntpp"](inner, a))
    assert truth(FN["ehMeet"](a, edge)) and truth(FN["rcc8ec"](a, edge))
    assert truth(FN["ehOverlap"](a, b)) and truth(FN["rcc8po"](a, b))
    touching_inner = lit("POLYGON ((0 0, 1 0, 1 1, 0 1, 0 0))")
    assert truth(FN["ehCovers"](a, touching_inner)) and truth(FN["rcc8tppi"](a, touching_inner))
    assert truth(FN["ehCoveredBy"](touching_inner, a)) and not truth(FN["ehCoveredBy"](inner, a))


def test_constructive_functions_match_shapely() -> None:
    a, b = lit(A), lit(B)
    ga, gb = shapely.from_wkt(A), shapely.from_wkt(B)
    for name, ref in [
        ("intersection", shapely.intersection),
        ("union", shapely.union),
        ("difference", shapely.difference),
        ("symDifference", shapely.symmetric_difference),
    ]:
        out = FN[name](a, b)
        assert out.value.startswith(f"<{LOCAL}> ")  # the result keeps the operands' CRS
        assert shapely.equals(parse_wkt(out.value).geom, ref(ga, gb)), name
    assert shapely.equals(
        parse_wkt(FN["envelope"](lit("LINESTRING (0 0, 3 1)")).value).geom, shapely.box(0, 0, 3, 1)
    )
    assert shapely.equals(
        parse_wkt(FN["convexHull"](lit("MULTIPOINT (0 0, 2 0, 1 3, 1 1)")).value).geom,
        shapely.from_wkt("POLYGON ((0 0, 2 0, 1 3, 0 0))"),
    )
    assert shapely.equals(parse_wkt(FN["boundary"](a).value).geom, ga.boundary)
    buf = parse_wkt(
        FN["buffer"](
            lit("POINT (0 0)"),
            ox.Literal("2", datatype=ox.NamedNode(XSD + "double")),
            ox.NamedNode(UOM + "metre"),
        ).value
    ).geom
    assert math.isclose(buf.area, shapely.Point(0, 0).buffer(2).area)
    assert FN["getSRID"](a).value == LOCAL


def test_distance_units_and_crs() -> None:
    p, q = lit("POINT (0 0)"), lit("POINT (3 4)")
    assert float(FN["distance"](p, q, ox.NamedNode(UOM + "metre")).value) == 5.0
    assert float(FN["distance"](p, q, ox.NamedNode(UOM + "kilometre")).value) == pytest.approx(0.005)
    assert FN["distance"](p, q, ox.NamedNode(UOM + "degree")) is None  # no angle in a metric frame
    # geographic: metres on the ellipsoid; 1 degree of latitude at the equator is 110.574 km
    g1, g2 = lit("POINT (0 0)", None), lit("POINT (0 1)", None)
    assert float(FN["distance"](g1, g2, ox.NamedNode(UOM + "metre")).value) == pytest.approx(110574.4, abs=1)
    assert float(FN["distance"](g1, g2, ox.NamedNode(UOM + "degree")).value) == pytest.approx(1.0)
    assert geodesic_m(0, 0, 0, 0) == 0.0
    # different frames do not mix: an expression error, i.e. unbound
    assert FN["distance"](p, g1, ox.NamedNode(UOM + "metre")) is None
    assert FN["sfIntersects"](p, g1) is None


def test_crs_prefix_axis_order_and_gml() -> None:
    assert parse_wkt(f"<{LOCAL}>POINT(1 2)").crs == LOCAL  # no space after the IRI is allowed
    assert parse_wkt("  POINT (1 2) ").crs == CRS84
    lat_first = parse_wkt("<http://www.opengis.net/def/crs/EPSG/0/4326> POINT (31.95 -88.38)")
    assert (lat_first.geom.x, lat_first.geom.y) == (-88.38, 31.95)
    assert parse_wkt("").geom.is_empty
    gml = ox.Literal(
        '<gml:Polygon xmlns:gml="http://www.opengis.net/ont/gml" srsName="' + LOCAL + '"><gml:exterior>'
        "<gml:LinearRing><gml:posList>0 0 4 0 4 4 0 4 0 0</gml:posList></gml:LinearRing></gml:exterior></gml:Polygon>",
        datatype=ox.NamedNode(GML_LITERAL),
    )
    g = parse_term(gml)
    assert g is not None and g.crs == LOCAL and shapely.equals(g.geom, shapely.from_wkt(A))
    assert truth(FN["sfEquals"](gml, lit(A)))
    out = FN["union"](gml, lit(A))
    assert out.datatype.value == GML_LITERAL and shapely.equals(parse_term(out).geom, g.geom)
    assert parse_term(ox.Literal("POLYGON ((0 0", datatype=ox.NamedNode(WKT_LITERAL))) is None
    assert FN["sfWithin"](ox.Literal("not a geometry"), lit(A)) is None


def test_functions_installed_in_store_sparql() -> None:
    s = GeoSparqlStore(EmbeddedStore(None))
    rows = s.select(
        f"PREFIX geof: <{GEOF}> PREFIX uom: <{UOM}> SELECT ?a ?b ?d ?w WHERE {{ "
        f"BIND(geof:distance(?a, ?b, uom:metre) AS ?d) BIND(geof:sfWithin(?b, ?a) AS ?w) }}",
        {"a": lit(A), "b": lit("POINT (1 1)")},
    )
    assert float(rows[0]["d"].value) == 0.0 and rows[0]["w"].value == "true"


def test_same_term_compares_values_and_geometries() -> None:
    dbl = ox.NamedNode(XSD + "double")
    assert same_term(ox.Literal("9387.01", datatype=dbl), ox.Literal("9387.0112", datatype=dbl))
    assert not same_term(ox.Literal("9387.01", datatype=dbl), ox.Literal("9194.95", datatype=dbl))
    boolean = ox.NamedNode(XSD + "boolean")
    assert same_term(ox.Literal("1", datatype=boolean), ox.Literal("true", datatype=boolean))
    assert same_term(lit("POLYGON ((0 0, 1 0, 1 1, 0 0))", None), lit("POLYGON((1 0,1 1,0 0,1 0))", CRS84))
    assert not same_term(lit(A), lit(A, None))  # different CRS
    x = {"f": ox.NamedNode("urn:x")}
    assert same_solutions([x, x], [x]) and not same_solutions([x], [{"f": ox.NamedNode("urn:y")}])


@pytest.mark.parametrize(
    "stem",
    ["query-r19-4-1", "query-r19-2-2", "query-r20-1", "query-r22-5-3", "query-r28-1", "query02", "query-r12"],
)
def test_compliance_benchmark_queries_embedded(stem: str) -> None:
    bench = shared("geosparql-benchmark")
    from bimloc.query.geosparql.compare import read_srx

    s = GeoSparqlStore(EmbeddedStore(None))
    s.load((bench / "gsb_dataset" / "dataset.rdf").read_bytes(), ox.RdfFormat.RDF_XML)
    got = s.select((bench / "gsb_queries" / f"{stem}.rq").read_text())
    answers = sorted((bench / "gsb_answers").glob(f"{stem}*.srx"))
    ok = [same_solutions(got, read_srx(a)[1]) for a in answers]
    if stem == "query-r19-2-2":  # the expected buffer is 10 degrees wide for "10 metres": we differ
        assert not any(ok)
        assert GEO in got[0]["buffer"].datatype.value
    else:
        assert any(ok), got


def test_strict_comparison_is_lexical_except_for_numbers() -> None:
    from bimloc.query.geosparql.compare import strict_solutions, strict_term

    dbl = ox.NamedNode(XSD + "double")
    assert strict_term(ox.Literal("9387.01", datatype=dbl), ox.Literal("9390", datatype=dbl))  # 1e-3
    assert not strict_term(ox.Literal("9387.01", datatype=dbl), ox.Literal("9400", datatype=dbl))
    assert strict_term(lit("POLYGON((0 0,1 0,1 1,0 0))", None), lit("POLYGON ((0 0, 1 0, 1 1, 0 0))", None))
    # the same geometry from another start vertex is equal leniently, not strictly
    assert not strict_term(lit("POLYGON((1 0,1 1,0 0,1 0))", None), lit("POLYGON((0 0,1 0,1 1,0 0))", None))
    boolean = ox.NamedNode(XSD + "boolean")
    assert not strict_term(ox.Literal("1", datatype=boolean), ox.Literal("true", datatype=boolean))
    x = {"f": ox.NamedNode("urn:x")}
    assert not strict_solutions([x, x], [x]) and strict_solutions([x, x], [x, x])


def test_geosparql_11_measures_checked_by_hand() -> None:
    sq = "POLYGON ((0 0, 0.01 0, 0.01 0.01, 0 0.01, 0 0))"  # CRS84, at the equator
    # a 0.01 degree square: 1113.2 m (equator, WGS84 a * pi/180 * 0.01) by 1105.7 m (meridian arc)
    a_m2 = float(FN["area"](lit(sq, None), ox.NamedNode(UOM + "squareMetre")).value)
    assert a_m2 == pytest.approx(1113.19 * 1105.74, rel=2e-3)
    per = float(FN["length"](lit(sq, None)).value)
    assert per == pytest.approx(2 * (1113.19 + 1105.74), rel=2e-3)
    # a storey frame is Cartesian metres
    assert float(FN["length"](lit("LINESTRING (0 0, 3 4)")).value) == 5.0
    assert float(FN["area"](lit(A)).value) == 16.0
    assert float(FN["area"](lit(A), ox.NamedNode(UOM + "hectare")).value) == pytest.approx(16e-4)
    assert FN["area"](lit(A), ox.NamedNode(UOM + "degree")) is None
    assert parse_wkt(FN["centroid"](lit(A)).value).geom.equals(shapely.Point(2, 2))
    t = FN["geometryType"](lit("LINESTRING (0 0, 3 4)"))
    assert t.value == "http://www.opengis.net/ont/sf#LineString" and t.datatype.value == XSD + "anyURI"


def test_transform_and_geojson() -> None:
    epsg = "http://www.opengis.net/def/crs/EPSG/0/"
    # UTM zone 32N's central meridian (9 E) at the equator is its false origin: E 500000, N 0
    utm = FN["transform"](lit("POINT (9 0)", None), ox.NamedNode(epsg + "32632"))
    g = parse_wkt(utm.value)
    assert g.crs == epsg + "32632"
    assert g.geom.x == pytest.approx(500_000, abs=1e-3) and g.geom.y == pytest.approx(0, abs=1e-3)
    back = parse_wkt(FN["transform"](utm, ox.NamedNode(CRS84)).value)
    assert back.geom.x == pytest.approx(9) and back.geom.y == pytest.approx(0, abs=1e-9)
    # EPSG:4326 literals are latitude first; GeoJSON is longitude first (RFC 7946)
    gj = FN["asGeoJSON"](lit("POINT (48.137 11.575)", epsg + "4326"))
    assert gj.datatype.value == GEO + "geoJSONLiteral"
    import json

    assert json.loads(gj.value) == {"type": "Point", "coordinates": [11.575, 48.137]}
    assert FN["asGeoJSON"](lit(A)) is None  # a storey's local frame is not on the earth
    assert FN["transform"](lit(A), ox.NamedNode(CRS84)) is None
