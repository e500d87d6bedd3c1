"""The remote backend against a real GeoSPARQL Fuseki on 127.0.0.1: the ingested example
building, the robot's query, toggling and the CLI through ``--store http://...``; and what
Fuseki's GeoSPARQL does with bimloc's local metric CRSs (measured here, written in README)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyoxigraph as ox
import pytest
from conftest import copy_example
from typer.testing import CliRunner

from bimloc import ontology
from bimloc.cli import app
from bimloc.core.errors import BimlocError
from bimloc.query import map as query_map
from bimloc.query import toggle
from bimloc.query.geosparql import GeoSparqlStore
from bimloc.query.remote import Endpoints, RemoteStore
from bimloc.query.sparqltext import bind_values
from bimloc.query.store import EmbeddedStore, GraphStore

REPO = Path(__file__).resolve().parents[1]
QUERIES = REPO / "examples" / "queries"
POSES = [(1.4, 1.4), (15.0, 1.4), (28.6, 10.0), (5.75, 18.6), (20.0, 18.6)]


def test_endpoints_derived_from_a_dataset_url() -> None:
    e = Endpoints.derive("http://h:3030/ds")
    assert (e.query, e.update, e.data) == (
        "http://h:3030/ds/query",
        "http://h:3030/ds/update",
        "http://h:3030/ds/data",
    )
    assert Endpoints.derive("http://h:3030/ds/query/") == e
    s = Endpoints.derive("http://127.0.0.1:7878/sparql")
    assert (s.query, s.update, s.data) == ("http://127.0.0.1:7878/sparql",) * 2 + (
        "http://127.0.0.1:7878/data",
    )


def test_bindings_become_values_of_serialised_terms() -> None:
    q = "SELECT ?s WHERE { ?s ?p ?o }"
    evil = ox.Literal('x" } ; DROP ALL ; #')
    out = bind_values(q, {"o": evil})
    assert out == 'SELECT ?s WHERE { VALUES (?o) { ("x\\" } ; DROP ALL ; #") }  ?s ?p ?o }'
    ox.Store().query(out)  # still one query, and a valid one
    with pytest.raises(BimlocError, match="only IRIs and literals"):
        bind_values(q, {"o": ox.BlankNode()})
    with pytest.raises(BimlocError, match="WHERE"):
        bind_values("DESCRIBE <urn:a>", {"o": evil})


@pytest.fixture(scope="module")
def local(example_store_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> EmbeddedStore:
    return EmbeddedStore(copy_example(example_store_dir, tmp_path_factory))


@pytest.fixture(scope="module")
def remote(fuseki, local: EmbeddedStore) -> RemoteStore:
    """The ingested building's map and catalog copied into Fuseki with replace_graphs (one update
    request carrying all of them). The 34k-triple ifcOWL graph is left out to keep the
    suite fast: the robot query and toggling read only the map."""
    os.environ.setdefault("BIMLOC_HTTP_TIMEOUT", "600")  # a loaded 2-core machine makes Fuseki slow
    r = RemoteStore(fuseki.url)
    r.update("DROP ALL")
    r.replace_graphs({g: triples(local, g) for g in (ontology.map_graph("building"), ontology.CATALOG_GRAPH)})
    yield r
    r.close()


def triples(store: GraphStore, graph: str) -> bytes:
    quads = store.quads(None, None, None, ox.NamedNode(graph))
    return ox.serialize([q.triple for q in quads], format=ox.RdfFormat.N_TRIPLES)


def canonical(data: bytes) -> set[tuple]:
    """Triples with numeric literals by value: Jena rewrites "0.000"^^xsd:double as "0.0E0"."""
    out = set()
    for t in ox.parse(data, ox.RdfFormat.N_TRIPLES):
        o = t.object
        numeric = isinstance(o, ox.Literal) and o.datatype.value.rsplit("#", 1)[-1] in (
            "double",
            "decimal",
            "integer",
            "float",
        )
        out.add((t.subject, t.predicate, float(o.value) if numeric else o))
    return out


def ids(features) -> list[str]:
    return sorted(f.iri for f in features)


def test_replace_graphs_copied_everything_and_left_no_staging(
    remote: RemoteStore, local: EmbeddedStore
) -> None:
    graphs = {r["g"].value for r in remote.select("SELECT DISTINCT ?g WHERE { GRAPH ?g { ?s ?p ?o } }")}
    # and the change log, which the replacement moved (robots polling Fuseki reload their map)
    assert graphs == {ontology.map_graph("building"), ontology.CATALOG_GRAPH, ontology.CHANGE_GRAPH}
    g = ontology.map_graph("building")
    there = remote.construct("CONSTRUCT { ?s ?p ?o } WHERE { GRAPH ?g { ?s ?p ?o } }", {"g": ox.NamedNode(g)})
    data = ox.serialize(there, format=ox.RdfFormat.N_TRIPLES)
    assert canonical(data) == canonical(triples(local, g))


def test_robot_query_is_the_same_as_embedded(remote: RemoteStore, local: EmbeddedStore) -> None:
    for x, y in POSES:
        here, there = (
            query_map.near(local, "Level 0", x, y, 6.0),
            query_map.near(remote, "Level 0", x, y, 6.0),
        )
        assert ids(there) == ids(here) and there
        assert {f.iri: f.geometry.wkt for f in there} == {f.iri: f.geometry.wkt for f in here}


def test_toggling_through_fuseki(remote: RemoteStore) -> None:
    before = ids(query_map.near(remote, "Level 0", 15.0, 1.4, 6.0))
    t = toggle.switch(remote, "disable", toggle.Selection(ifc_class="IfcColumn"), agent="frank")
    assert len(t.features) == 8
    after = ids(query_map.near(remote, "Level 0", 15.0, 1.4, 6.0))
    assert set(before) - set(after) == {f for f in t.features if f in before} != set()
    assert toggle.history(remote)[0]["agentName"].value == "frank"
    u = toggle.undo(remote)
    assert set(u.features) == set(t.features)
    assert ids(query_map.near(remote, "Level 0", 15.0, 1.4, 6.0)) == before


def test_cli_through_the_url(remote: RemoteStore, fuseki) -> None:
    runner = CliRunner()

    def run(*args: str) -> str:
        r = runner.invoke(app, list(args), catch_exceptions=False)
        assert r.exit_code == 0, r.output
        return r.stdout

    out = json.loads(
        run("query", "--store", fuseki.url, str(QUERIES / "01-walls-per-storey.rq"), "-f", "json")
    )
    assert [b["walls"]["value"] for b in out["results"]["bindings"]] == ["16", "16"]
    csv_out = run("query", "--store", fuseki.url, str(QUERIES / "11-storeys.rq"), "-f", "csv")
    assert csv_out.splitlines()[0] == "building,storey,name,elevation,minFaceLength,crs"
    near = json.loads(
        run("near", "--store", fuseki.url, "--storey", "Level 0", "--pose", "15", "1.4", "0", "-f", "json")
    )
    assert "IfcColumn" in {r["ifcClass"] for r in near}
    assert "disabled 8 feature(s)" in run(
        "features", "disable", "--store", fuseki.url, "--class", "IfcColumn", "--agent", "gina"
    )
    listed = json.loads(run("features", "list", "--store", fuseki.url, "--class", "IfcColumn", "-f", "json"))
    assert {r["state"] for r in listed} == {"disabled"}
    assert "enabled 8 feature(s) again" in run("features", "undo", "--store", fuseki.url)


def test_syntax_errors_from_fuseki_name_the_position(remote: RemoteStore) -> None:
    with pytest.raises(BimlocError, match=r"HTTP 400: .*line 2, column"):
        remote.select("SELECT ?s\nWHERE { ?s ?p }")


def test_hostile_binding_is_inert_remotely(remote: RemoteStore) -> None:
    n = remote.select("SELECT (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } }")[0]["n"].value
    with pytest.raises(BimlocError, match="no storey"):
        query_map.near(remote, 'Level 0" } } ; DROP ALL ; #', 1, 1)
    rows = remote.select("SELECT ?s WHERE { ?s ?p ?label }", {"label": ox.Literal('x" } ; DROP ALL ; #')})
    assert rows == []
    assert remote.select("SELECT (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } }")[0]["n"].value == n


# --- What Fuseki's GeoSPARQL does with a local (non-EPSG) metric CRS --------------------------
DISTANCE = (
    ontology.sparql_prefixes()
    + """
SELECT ?metre ?degree WHERE {
  ?storey a bot:Storey ; rdfs:label "Level 0" ; blc:crs ?crs .
  BIND(STRDT(CONCAT("<", STR(?crs), "> POINT (0 0)"), geo:wktLiteral) AS ?a)
  BIND(STRDT(CONCAT("<", STR(?crs), "> POINT (3 4)"), geo:wktLiteral) AS ?b)
  BIND(geof:distance(?a, ?b, uom:metre) AS ?metre)
  BIND(geof:distance(?a, ?b, uom:degree) AS ?degree)
}"""
)


def test_fuseki_distance_in_a_local_crs(remote: RemoteStore, local: EmbeddedStore) -> None:
    """Measured: in metres Fuseki leaves the distance unbound; in degrees it returns the plain
    Cartesian value (5 for a 3-4-5 triangle). bimloc's own functions answer 5 m."""
    rows = remote.select(DISTANCE)
    assert len(rows) == 1 and "metre" not in rows[0]
    assert float(rows[0]["degree"].value) == pytest.approx(5.0)
    here = GeoSparqlStore(local).select(DISTANCE)
    assert float(here[0]["metre"].value) == pytest.approx(5.0)


def test_example_spatial_query_finds_nothing_on_fuseki(remote: RemoteStore, local: EmbeddedStore) -> None:
    """Consequence: a metric FILTER on geof:distance silently matches nothing on Fuseki, which
    is why bimloc's near() takes geometry from the store and measures distance client-side."""
    text = (QUERIES / "02-columns-near-a-point.rq").read_text()
    assert remote.select(text) == []
    assert len(GeoSparqlStore(local).select(text)) == 1


def test_fuseki_mixes_storey_crss_without_complaint(remote: RemoteStore) -> None:
    """Two different local CRS IRIs (two storeys) are compared as if they were one frame."""
    q = (
        ontology.sparql_prefixes()
        + """
SELECT ?d WHERE {
  ?s0 a bot:Storey ; rdfs:label "Level 0" ; blc:crs ?c0 . ?s1 a bot:Storey ; rdfs:label "Level 1" ; blc:crs ?c1 .
  BIND(geof:distance(STRDT(CONCAT("<", STR(?c0), "> POINT (0 0)"), geo:wktLiteral),
                     STRDT(CONCAT("<", STR(?c1), "> POINT (3 4)"), geo:wktLiteral), uom:degree) AS ?d)
}"""
    )
    rows = remote.select(q)
    assert float(rows[0]["d"].value) == pytest.approx(5.0)
