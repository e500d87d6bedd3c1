"""``bimloc export``: every format carries the map that is in the store (checked by parsing each
output back and comparing graphs, not by looking for strings)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rdflib import Dataset, Graph, URIRef
from rdflib.compare import isomorphic
from typer.testing import CliRunner

from bimloc import ontology as O
from bimloc.cli import app
from bimloc.errors import BimlocError
from bimloc.ingest.export import export
from bimloc.ingest.robotmap import build_map
from bimloc.query.store import EmbeddedStore

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "building.ifc"


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    import ifcopenshell

    result = build_map(ifcopenshell.open(str(EXAMPLE)), "building")
    path = tmp_path_factory.mktemp("store") / "db"
    store = EmbeddedStore(path)
    store.replace_graphs({O.map_graph("building"): result.ntriples})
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
    assert face["represents"] in nodes and face["perceivable_by"] == O.LIDAR2D
    assert face["hasGeometry"] in nodes and nodes[face["hasGeometry"]]["asWKT"].startswith("<")
    storey = next(n for n in nodes.values() if n.get("@type") == "Storey")
    assert storey["minFaceLength"] == "1.2"


def test_nquads_keep_the_map_graph(stored):
    path, expected, _ = stored
    ds = Dataset()
    ds.parse(data=export(path, "nq", model="building"), format="nquads")
    g = ds.graph(URIRef(O.map_graph("building")))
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
    assert fc["type"] == "FeatureCollection" and fc["crs"]["properties"]["name"] == level0.storey.crs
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
    with pytest.raises(BimlocError, match="no such store"):
        export(str(tmp_path / "missing"), "ttl")
