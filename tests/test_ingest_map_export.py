"""``bimloc export``: every format carries the map that is in the store (checked by parsing each
output back and comparing graphs or grids, not by looking for strings)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely
from rdflib import Dataset, Graph, URIRef
from rdflib.compare import isomorphic
from typer.testing import CliRunner

from bimloc import ontology
from bimloc.cli import app
from bimloc.core.errors import BimlocError
from bimloc.ingest.robotmap import build_map
from bimloc.query.export import export
from bimloc.query.map import resolve_storey, storey_features
from bimloc.query.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, rasterise, read_nav2, write_nav2
from bimloc.query.store import EmbeddedStore

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "building.ifc"


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    import ifcopenshell

    result = build_map(ifcopenshell.open(str(EXAMPLE)), "building")
    path = tmp_path_factory.mktemp("store") / "db"
    store = EmbeddedStore(path)
    store.replace_graphs({ontology.map_graph("building"): result.ntriples})
    store.close()
    return str(path), Graph().parse(data=result.ntriples, format="nt"), result


def test_turtle_and_jsonld_are_the_map(stored):
    path, expected, _ = stored
    ttl = Graph().parse(data=export(path, "ttl"), format="turtle")
    assert isomorphic(ttl, expected)
    doc = export(path, "jsonld")
    parsed = json.loads(doc)
    assert parsed["@context"]["represents"] == {"@id": "blc:represents", "@type": "@id"}
    assert isomorphic(Graph().parse(data=doc, format="json-ld"), expected)


def test_jsonld_reads_as_a_property_graph(stored):
    path, _, _ = stored
    nodes = {n["@id"]: n for n in json.loads(export(path, "jsonld"))["@graph"]}
    face = next(n for n in nodes.values() if "WallFaceFeature" in n.get("@type", []))
    assert face["represents"] in nodes and face["perceivable_by"] == ontology.LIDAR2D
    assert face["hasGeometry"] in nodes and nodes[face["hasGeometry"]]["asWKT"].startswith("<")
    storey = next(n for n in nodes.values() if n.get("@type") == "Storey")
    assert storey["minFaceLength"] == "1.2"


def test_nquads_keep_the_map_graph(stored):
    path, expected, _ = stored
    ds = Dataset()
    ds.parse(data=export(path, "nq", model="building"), format="nquads")
    g = ds.graph(URIRef(ontology.map_graph("building")))
    assert isomorphic(Graph() + g, expected)


def test_geojson_one_collection_per_storey(stored, tmp_path):
    path, _, result = stored
    out = tmp_path / "gj"
    res = CliRunner().invoke(app, ["export", "--store", path, "--format", "geojson", "-o", str(out)])
    assert res.exit_code == 0, res.output
    files = sorted(p.name for p in out.iterdir())
    assert files == ["Level-0.geojson", "Level-1.geojson"]
    fc = json.loads((out / "Level-0.geojson").read_text())
    level0 = result.storeys[0]
    assert fc["type"] == "FeatureCollection" and "crs" not in fc  # RFC 7946 removed it
    assert fc["coordinateFrame"]["storeyCrs"] == level0.storey.crs
    kinds = [f["properties"]["kind"] for f in fc["features"]]
    assert kinds.count("wall_face") == len(level0.faces)
    assert kinds.count("corner") == len(level0.corners) and kinds.count("column") == len(level0.columns)
    glass = [f for f in fc["features"] if f["properties"]["glass"]]
    assert glass and not any(f["properties"]["perceivable"] for f in glass)
    col = next(f for f in fc["features"] if f["properties"]["kind"] == "column")
    assert col["geometry"]["type"] == "Polygon" and col["properties"]["ifcClass"] == "IfcColumn"


def test_errors_are_one_line(stored, tmp_path):
    path, _, _ = stored
    with pytest.raises(BimlocError, match="no map for model 'nope'"):
        export(path, "ttl", model="nope")
    with pytest.raises(BimlocError, match="unknown export format"):
        export(path, "xml")
    res = CliRunner().invoke(app, ["export", "--store", path, "--format", "geojson"])
    assert res.exit_code != 0 and "2 storeys" in str(res.exception)
    with pytest.raises(BimlocError, match="no store here"):
        export(str(tmp_path / "missing"), "ttl")


# -- nav2: the map_server files, read back the way nav2_map_server reads them, hold exactly the
# storey's perceivable geometry (walls where the map has them, nothing elsewhere, glass left out)
def _level0(path: str) -> list:
    store = EmbeddedStore(path, read_only=True)
    try:
        return storey_features(store, resolve_storey(store, "Level 0"))
    finally:
        store.close()


def test_export_nav2_reads_back_as_the_perceivable_geometry(stored, tmp_path):
    path, feats = stored[0], _level0(stored[0])
    out = tmp_path / "maps"
    r = CliRunner().invoke(
        app, ["export", "--store", path, "--format", "nav2", "-o", str(out), "--storey", "Level 0"]
    )
    assert r.exit_code == 0, r.output
    grid = read_nav2(out / "Level-0.yaml")
    assert grid.resolution == 0.05
    assert set(np.unique(grid.cells)) == {FREE, OCCUPIED}
    walls = [f for f in feats if f.perceivable and not f.glass and f.kind != "corner"]
    lines = shapely.union_all([f.geometry.exterior if f.kind == "column" else f.geometry for f in walls])
    occupied = grid.occupied_points()
    # every occupied cell centre lies on the map's geometry (within the cell's half-diagonal)
    d = shapely.distance(shapely.points(occupied), lines)
    assert d.max() <= 0.05 * np.sqrt(0.5) + 1e-9
    # every metre of perceivable wall is occupied in the map
    for f in walls:
        g = f.geometry.exterior if f.kind == "column" else f.geometry
        pts = np.array([g.interpolate(s).coords[0][:2] for s in np.linspace(0, g.length, 7)])
        ij = np.floor((pts - grid.origin) / grid.resolution).astype(int)
        assert (grid.cells[ij[:, 1], ij[:, 0]] == OCCUPIED).all(), f.iri
    # glass is not perceivable by the LiDAR, so AMCL must not expect returns from it
    glass = [f for f in feats if f.glass and f.kind == "wall_face"]
    assert glass
    for f in glass:
        mid = np.array(f.geometry.interpolate(0.5, normalized=True).coords[0][:2])
        if shapely.distance(shapely.Point(mid), lines) > 0.2:
            i, j = np.floor((mid - grid.origin) / grid.resolution).astype(int)
            assert grid.cells[j, i] == FREE
    # the files are the rasteriser's grid, unchanged by the round trip
    again = rasterise(feats, 0.05)
    np.testing.assert_array_equal(grid.cells, again.cells)
    assert grid.origin == pytest.approx(again.origin, abs=1e-12)


def test_yaml_has_what_map_server_requires(stored, tmp_path):
    path = stored[0]
    r = CliRunner().invoke(app, ["export", "--store", path, "--format", "nav2", "-o", str(tmp_path)])
    assert r.exit_code == 0, r.output
    maps = sorted(tmp_path.glob("*.yaml"))
    assert [m.stem for m in maps] == ["Level-0", "Level-1"]  # the roof storey has no walls
    text = maps[0].read_text()
    for key in ("image: Level-0.pgm", "mode: trinary", "resolution: 0.05", "negate: 0", "origin: ["):
        assert key in text
    assert (tmp_path / "Level-0.pgm").read_bytes().startswith(b"P5\n")


def test_unknown_cells_and_map_saver_conventions(tmp_path):
    cells = np.array([[OCCUPIED, FREE, UNKNOWN], [FREE, FREE, OCCUPIED]], dtype=np.int8)
    grid = OccupancyGrid(cells, 0.1, (-1.5, 2.0))
    y = write_nav2(grid, tmp_path, "m")
    back = read_nav2(y)
    np.testing.assert_array_equal(back.cells, cells)
    assert back.origin == (-1.5, 2.0) and back.resolution == 0.1
    # first PGM row is the top of the map (largest y): row 1 of the grid
    assert (tmp_path / "m.pgm").read_bytes()[-6:] == bytes([254, 254, 0, 0, 254, 205])


def test_export_nav2_needs_a_directory(stored):
    path = stored[0]
    r = CliRunner().invoke(app, ["export", "--store", path, "--format", "nav2"])
    assert r.exit_code != 0 and "pass -o DIRECTORY" in str(r.exception)
