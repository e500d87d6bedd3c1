"""Every query in examples/queries, against the hand-written sample graph (exact answers) and
against the ingested example building (answers that follow from examples/README.md)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyoxigraph as ox
import pytest
from conftest import copy_example

from bimloc.query.open import open_store
from bimloc.query.store import GraphStore
from bimloc.query.toggle import Selection, switch

REPO = Path(__file__).resolve().parents[1]
QUERIES = REPO / "examples" / "queries"
SAMPLE = QUERIES / "sample-map.trig"
M = "https://w3id.org/bimloc/model/sample/"


def run(store, name: str, bindings=None) -> list[dict[str, str]]:
    rows = store.select((QUERIES / f"{name}.rq").read_text(), bindings)
    return [{k: v.value for k, v in r.items()} for r in rows]


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> GraphStore:
    s = open_store(tmp_path_factory.mktemp("sample") / "store")
    s.load(SAMPLE.read_bytes(), ox.RdfFormat.TRIG)
    switch(s, "disable", Selection(ifc_class="IfcColumn"), agent="erin")
    return s


@pytest.fixture(scope="module")
def building(example_store_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> GraphStore:
    return open_store(copy_example(example_store_dir, tmp_path_factory))


def test_there_are_at_least_ten_documented_queries() -> None:
    files = sorted(QUERIES.glob("*.rq"))
    assert len(files) >= 10
    for f in files:
        assert f.read_text().startswith("# "), f"{f.name} needs a one-line summary comment"


def test_walls_per_storey(sample, building) -> None:
    assert [(r["storeyName"], r["walls"]) for r in run(sample, "01-walls-per-storey")] == [
        ("Level 0", "3"),
        ("Level 1", "1"),
    ]
    assert [(r["storeyName"], r["walls"]) for r in run(building, "01-walls-per-storey")] == [
        ("Level 0", "16"),
        ("Level 1", "16"),
    ]


def test_columns_near_a_point(sample, building) -> None:
    # the sample's only column is switched off for the LiDAR, but it is still in the model
    rows = run(sample, "02-columns-near-a-point")
    assert [r["column"] for r in rows] == [M + "IfcColumn_20"]
    assert float(rows[0]["distance"]) == pytest.approx(0.3 * 2**0.5)
    # building: the round column at (0.6, 10) r 0.2 is 7.2 m from (4.5, 3.5); (15, 0.5) is 10 m away
    rows = run(building, "02-columns-near-a-point")
    assert len(rows) == 1 and float(rows[0]["distance"]) == pytest.approx(
        ((3.9**2 + 6.5**2) ** 0.5) - 0.2, abs=0.02
    )


def test_perceivable_elements(sample, building) -> None:
    got = {r["class"]: int(r["elements"]) for r in run(sample, "03-perceivable-elements")}
    assert got == {"IfcWall": 3, "IfcWallStandardCase": 1}  # the column is disabled, glass never perceivable
    got = {r["class"]: int(r["elements"]) for r in run(building, "03-perceivable-elements")}
    assert got == {"IfcWall": 32, "IfcColumn": 8}


def test_elements_of_a_space(sample, building) -> None:
    rows = run(sample, "04-elements-of-a-space")
    assert {r["spaceName"] for r in rows} == {"Room 1"} and len(rows) == 4
    corridor = [r for r in run(building, "04-elements-of-a-space") if r["spaceName"] == "Level 0 Corridor"]
    assert "IfcCurtainWall" in {r["class"] for r in corridor}


def test_glass_walls(sample, building) -> None:
    rows = run(sample, "05-glass-walls")
    assert [(r["class"], r["perceivable"]) for r in rows] == [("IfcCurtainWall", "false")]
    rows = run(building, "05-glass-walls")
    assert len(rows) == 2 and {r["perceivable"] for r in rows} == {"false"}


def test_door_widths(sample, building) -> None:
    assert [(r["name"], float(r["width"])) for r in run(sample, "06-door-widths")] == [
        ("Door 900", 0.9),
        ("Door 1000", 1.0),
    ]
    widths = [float(r["width"]) for r in run(building, "06-door-widths")]
    assert len(widths) == 18 and set(widths) == {900.0, 1000.0}  # millimetres in that file


def test_property_sets_of_an_element(sample) -> None:
    rows = run(sample, "07-property-sets-of-an-element", {"globalId": ox.Literal("0wall10SouthXXXXXXXXXX")})
    assert sorted((r["pset"], r["property"], r["value"]) for r in rows) == [
        ("Pset_WallCommon", "FireRating", "EI60"),
        ("Pset_WallCommon", "IsExternal", "true"),
    ]
    assert run(sample, "07-property-sets-of-an-element", {"globalId": ox.Literal('x" } #')}) == []


def test_disabled_features_and_who(sample, building) -> None:
    rows = run(sample, "08-disabled-features")
    assert [(r["class"], r["who"]) for r in rows] == [("IfcColumn", "erin")]
    assert run(building, "08-disabled-features") == []


def test_most_associated_elements(sample) -> None:
    rows = run(sample, "09-most-associated-elements")
    assert [(r["element"].removeprefix(M), r["associations"]) for r in rows] == [
        ("IfcWall_10", "5"),
        ("IfcColumn_20", "1"),
    ]


def test_features_per_storey(sample, building) -> None:
    rows = {
        (r["storeyName"], r["kind"].rsplit("#")[1]): (r["features"], r["perceivable"])
        for r in run(sample, "10-features-per-storey")
    }
    assert rows[("Level 0", "WallFaceFeature")] == ("4", "3")  # the glass face is not perceivable
    assert rows[("Level 0", "ColumnFeature")] == ("1", "0")  # switched off
    rows = run(building, "10-features-per-storey")
    assert {r["storeyName"] for r in rows} == {"Level 0", "Level 1"}
    assert {r["features"] for r in rows if r["kind"].endswith("ColumnFeature")} == {"4"}


def test_storeys(sample, building) -> None:
    assert [(r["name"], float(r["elevation"])) for r in run(sample, "11-storeys")] == [
        ("Level 0", 0.0),
        ("Level 1", 3.5),
    ]
    assert [(r["name"], float(r["elevation"])) for r in run(building, "11-storeys")] == [
        ("Level 0", 0.0),
        ("Level 1", 3.5),
    ]


def test_long_wall_faces(sample, building) -> None:
    assert [float(r["length"]) for r in run(sample, "12-long-wall-faces")] == pytest.approx([10.0, 6.0])
    lengths = [float(r["length"]) for r in run(building, "12-long-wall-faces")]
    assert max(lengths) == pytest.approx(30.3, abs=0.05)  # the outer wall's outer face, 30 m + 2 x 0.15


def test_models_in_store(sample, building) -> None:
    rows = run(sample, "13-models-in-store")
    assert {(r["thing"].rsplit("/", 1)[1], r["complete"]) for r in rows} == {
        ("sample", "true"),
        ("sample-run", "true"),
    }
    assert {r["thing"].rsplit("/", 1)[1] for r in run(building, "13-models-in-store")} >= {"building"}


def _rows(values: list[dict[str, str]]) -> list[tuple[tuple[str, str], ...]]:
    return sorted(tuple(sorted(r.items())) for r in values)


def test_every_query_answers_alike_on_serve_and_embedded(example_store_dir, tmp_path) -> None:
    """What a BIM engineer types into ``bimloc serve``'s SPARQL box gives what ``bimloc query``
    gives on the same store: every example query, unbound as on the endpoint (the GeoSPARQL
    functions and the worker's guard included), on the example building with the sample graph
    (a run, a switch) loaded beside it so that no query answers empty."""
    import httpx
    from hardening_util import served

    store = Path(shutil.copytree(example_store_dir, tmp_path / "store"))
    embedded = open_store(store)
    embedded.load(SAMPLE.read_bytes(), ox.RdfFormat.TRIG)
    switch(embedded, "disable", Selection(ifc_class="IfcColumn"), agent="erin")
    want = {q.name: _rows(run(embedded, q.stem)) for q in sorted(QUERIES.glob("*.rq"))}
    embedded.close()
    assert all(want.values()), [name for name, rows in want.items() if not rows]
    with served(store, "t0ken") as url:
        for q in sorted(QUERIES.glob("*.rq")):
            r = httpx.post(
                url,
                data={"query": q.read_text()},
                headers={"Accept": "application/sparql-results+json"},
                timeout=60,
            )
            assert r.status_code == 200, (q.name, r.status_code, r.text)
            got = [{k: v["value"] for k, v in b.items()} for b in r.json()["results"]["bindings"]]
            assert _rows(got) == want[q.name], q.name
