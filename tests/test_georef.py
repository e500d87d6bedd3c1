"""Georeferencing: the map transform ingest records per storey, and the GeoJSON export that
uses it. Points are computed by hand from the IFC's own map-conversion attributes (read raw,
placement chains resolved by the tests' own numpy code), then looked for in the export."""

from __future__ import annotations

import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import shapely
from test_ingest_map_checks import placement_by_hand

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.ingest.robotmap import build_map
from bimloc.query.export import geojson, map_graphs, parse_crs
from bimloc.query.georef import epsg_code, map_transform, transform_points
from bimloc.query.store import EmbeddedStore

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "building.ifc"
SHARED_IFC = ROOT.parent / "shared" / "data" / "ifc"


def _store(ifc_file, model_id: str) -> tuple[EmbeddedStore, object]:
    result = build_map(ifc_file, model_id)
    store = EmbeddedStore(None)
    store.replace_graphs({ontology.map_graph(model_id): result.ntriples})
    return store, result


def _by_hand(ifc_file, storey_name: str, xy: tuple[float, float]) -> tuple[float, float]:
    """Easting, northing of storey-frame point ``xy`` (m): IfcMapConversion's formula on the
    raw attributes, E = Eastings + Scale (cos t X - sin t Y), N = Northings + Scale (sin t X +
    cos t Y), (X, Y) the world point in the file's length unit (mm here), t from the x axis."""
    unit = 0.001  # the example building is in millimetres (examples/README.md)
    (mc,) = ifc_file.by_type("IfcMapConversion")
    storey = next(s for s in ifc_file.by_type("IfcBuildingStorey") if s.Name == storey_name)
    world = placement_by_hand(storey.ObjectPlacement, unit) @ np.array([xy[0], xy[1], 0.0, 1.0])
    x, y = world[0] / unit, world[1] / unit  # in the model's unit, as IfcMapConversion takes them
    t = math.atan2(mc.XAxisOrdinate, mc.XAxisAbscissa)
    return (
        mc.Eastings + mc.Scale * (math.cos(t) * x - math.sin(t) * y),
        mc.Northings + mc.Scale * (math.sin(t) * x + math.cos(t) * y),
    )


@pytest.fixture(scope="module")
def example():
    import ifcopenshell

    f = ifcopenshell.open(str(EXAMPLE))
    store, result = _store(f, "building")
    yield f, store, result
    store.close()


def _column_centre(fc: dict) -> list[shapely.Point]:
    from shapely.geometry import shape

    return [
        shape(feat["geometry"]).centroid
        for feat in fc["features"]
        if feat["properties"]["kind"] == "column" and feat["geometry"]["type"] == "Polygon"
    ]


def test_example_map_transform_is_the_ifc_map_conversion(example):
    f, store, result = example
    level0 = next(sm.storey for sm in result.storeys if sm.storey.label == "Level 0")
    mt = map_transform(store, level0.crs)
    assert mt is not None and mt.source == "IfcMapConversion" and mt.epsg == 32631
    for xy in [(0.0, 0.0), (15.0, 0.5), (29.4, 10.0)]:
        got = mt.apply(np.array([xy]))[0]
        assert np.hypot(*(got - _by_hand(f, "Level 0", xy))) < 1e-3
    level1 = next(sm.storey for sm in result.storeys if sm.storey.label == "Level 1")
    assert map_transform(store, level1.crs).origin[2] == pytest.approx(17.0 + 3.5)


def test_geojson_projected_lands_on_the_hand_computed_point(example):
    f, store, _ = example
    fc = geojson(store, map_graphs(store), crs=32631)["Level 0"]
    assert "crs" not in fc and fc["coordinateFrame"]["kind"] == "projected"
    # the rectangular column at (15.0, 0.5) of the storey frame (examples/README.md)
    e, n = _by_hand(f, "Level 0", (15.0, 0.5))
    gaps = [p.distance(shapely.Point(e, n)) for p in _column_centre(fc)]
    assert min(gaps) < 1.0, gaps


def test_geojson_is_wgs84_lon_lat_when_georeferenced(example):
    from pyproj import Geod, Transformer

    f, store, _ = example
    fc = geojson(store, map_graphs(store))["Level 0"]
    assert "crs" not in fc and fc["coordinateFrame"]["kind"] == "wgs84"
    e, n = _by_hand(f, "Level 0", (15.0, 0.5))
    lon, lat = Transformer.from_crs("EPSG:32631", "EPSG:4326", always_xy=True).transform(e, n)
    assert 5.4 < lon < 5.6 and 51.4 < lat < 51.5  # Eindhoven, longitude first (RFC 7946)
    geod = Geod(ellps="WGS84")
    gaps = [geod.inv(lon, lat, p.x, p.y)[2] for p in _column_centre(fc)]
    assert min(gaps) < 1.0, gaps
    # a wall face 10 m long in the storey frame is 10 m long on the ellipsoid (scale 1, UTM's
    # own scale error ~4e-4 here)
    face = next(x for x in fc["features"] if x["properties"]["kind"] == "wall_face")
    (lo0, la0), (lo1, la1) = face["geometry"]["coordinates"][0], face["geometry"]["coordinates"][-1]
    assert geod.inv(lo0, la0, lo1, la1)[2] > 0.1


def _ifc2x3_with_psets(georeferenced: bool):
    import ifcopenshell
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.geometry
    import ifcopenshell.api.project
    import ifcopenshell.api.pset
    import ifcopenshell.api.root
    import ifcopenshell.api.unit

    f = ifcopenshell.api.project.create_file(version="IFC2X3")
    # IFC2X3 roots need an owner history: a user and an application the API finds by type
    person = f.create_entity("IfcPerson", FamilyName="test")
    org = f.create_entity("IfcOrganization", Name="bimloc")
    f.create_entity("IfcPersonAndOrganization", ThePerson=person, TheOrganization=org)
    f.create_entity(
        "IfcApplication",
        ApplicationDeveloper=org,
        Version="0",
        ApplicationFullName="t",
        ApplicationIdentifier="t",
    )
    project = ifcopenshell.api.root.create_entity(f, ifc_class="IfcProject", name="p")
    unit = ifcopenshell.api.unit.add_si_unit(f, unit_type="LENGTHUNIT")
    ifcopenshell.api.unit.assign_unit(f, units=[unit])
    ifcopenshell.api.context.add_context(f, context_type="Model")
    site = ifcopenshell.api.root.create_entity(f, ifc_class="IfcSite", name="s")
    building = ifcopenshell.api.root.create_entity(f, ifc_class="IfcBuilding", name="b")
    storey = ifcopenshell.api.root.create_entity(f, ifc_class="IfcBuildingStorey", name="L0")
    ifcopenshell.api.aggregate.assign_object(f, products=[site], relating_object=project)
    ifcopenshell.api.aggregate.assign_object(f, products=[building], relating_object=site)
    ifcopenshell.api.aggregate.assign_object(f, products=[storey], relating_object=building)
    c, s = math.cos(math.radians(90)), math.sin(math.radians(90))
    m = np.array([[c, -s, 0, 10.0], [s, c, 0, 20.0], [0, 0, 1, 2.0], [0, 0, 0, 1]])
    for p in (site, building):
        ifcopenshell.api.geometry.edit_object_placement(f, product=p)
    ifcopenshell.api.geometry.edit_object_placement(f, product=storey, matrix=m)
    if georeferenced:
        conv = ifcopenshell.api.pset.add_pset(f, product=project, name="ePSet_MapConversion")
        ifcopenshell.api.pset.edit_pset(
            f,
            pset=conv,
            properties={"Eastings": 500000.0, "Northings": 6000000.0, "OrthogonalHeight": 5.0,
                        "XAxisAbscissa": 0.0, "XAxisOrdinate": 1.0, "Scale": 1.0},
        )  # fmt: skip
        crs = ifcopenshell.api.pset.add_pset(f, product=project, name="ePSet_ProjectedCRS")
        ifcopenshell.api.pset.edit_pset(f, pset=crs, properties={"Name": "EPSG:25832"})
    return f


def test_ifc2x3_property_set_convention():
    f = _ifc2x3_with_psets(georeferenced=True)
    store, result = _store(f, "old")
    (sm,) = result.storeys
    mt = map_transform(store, sm.storey.crs)
    assert mt is not None and mt.source == "ePSet_MapConversion" and mt.epsg == 25832
    # by hand: storey point (1, 0) -> world (10, 21) (storey turned 90 degrees, at (10, 20));
    # map x axis along north: E = 500000 - 21, N = 6000000 + 10
    assert mt.apply(np.array([[1.0, 0.0]]))[0] == pytest.approx([500000.0 - 21.0, 6000000.0 + 10.0])
    assert mt.height(0.0) == pytest.approx(7.0)
    store.close()


def test_not_georeferenced_is_local_metres_without_crs_member():
    f = _ifc2x3_with_psets(georeferenced=False)
    store, _ = _store(f, "plain")
    (fc,) = geojson(store, map_graphs(store)).values()
    assert "crs" not in fc and fc["coordinateFrame"]["kind"] == "local"
    assert "not georeferenced" in fc["coordinateFrame"]["note"]
    with pytest.raises(BimlocError, match="no map conversion"):
        geojson(store, map_graphs(store), crs=25832)
    store.close()


def test_crs_option_is_an_epsg_code():
    assert parse_crs("EPSG:25832") == 25832 and parse_crs(None) is None
    assert epsg_code("urn:ogc:def:crs:EPSG::2056") == 2056
    assert epsg_code(ontology.epsg_crs(4326)) == 4326
    with pytest.raises(BimlocError, match="give an EPSG code"):
        parse_crs("WGS84")


def _georeferenced_shared() -> list[Path]:
    pattern = re.compile(rb"IFCMAPCONVERSION\(|ePSet_MapConversion", re.IGNORECASE)
    return [p for p in sorted(SHARED_IFC.glob("*.ifc")) if pattern.search(p.read_bytes())]


def test_real_georeferenced_model():
    if not SHARED_IFC.is_dir():
        pytest.skip(f"{SHARED_IFC} is absent")
    found = _georeferenced_shared()
    if not found:
        names = ", ".join(p.name for p in sorted(SHARED_IFC.glob("*.ifc")))
        pytest.skip(f"none of the shared models has an IfcMapConversion or ePSet_MapConversion ({names})")
    import ifcopenshell

    for path in found:
        f = ifcopenshell.open(str(path))
        store, result = _store(f, path.stem)
        crs = result.storeys[0].storey.crs
        mt = map_transform(store, crs)
        assert mt is not None, path
        fc = next(iter(geojson(store, map_graphs(store)).values()))
        assert "crs" not in fc and fc["coordinateFrame"]["kind"] in ("wgs84", "local")
        store.close()


def test_export_cli_says_which_coordinates(example, tmp_path):
    from typer.testing import CliRunner

    from bimloc.cli import app

    path = tmp_path / "db"
    _, _, result = example
    s = EmbeddedStore(path)
    s.replace_graphs({ontology.map_graph("building"): result.ntriples})
    s.close()
    out = tmp_path / "gj"
    res = CliRunner().invoke(app, ["export", "--store", str(path), "-f", "geojson", "-o", str(out)])
    assert res.exit_code == 0 and "WGS84" in res.output, res.output
    res = CliRunner().invoke(
        app, ["export", "--store", str(path), "-f", "geojson", "-o", str(out), "--crs", "EPSG:25831"]
    )
    assert res.exit_code == 0 and "EPSG/0/25831" in res.output, res.output
    fc = json.loads((out / "Level-0.geojson").read_text())
    assert fc["coordinateFrame"]["crs"] == ontology.epsg_crs(25831)


def test_one_point_projects_as_it_does_among_others_and_without_a_numpy_deprecation():
    from pyproj import Transformer

    tr = Transformer.from_crs("EPSG:32631", "EPSG:4326", always_xy=True)
    xy = np.array([[650000.0, 5700000.0], [650010.0, 5700020.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # NumPy >= 1.25 with pyproj < 3.8
        one = transform_points(tr, xy[:1])
    assert one.shape == (1, 2)
    np.testing.assert_allclose(one, transform_points(tr, xy)[:1], rtol=0, atol=1e-12)
