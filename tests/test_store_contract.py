"""One contract for every store: embedded, embedded with GeoSPARQL, a real Fuseki (remote:
URLs derived from the dataset URL; and given explicitly, with HTTP Basic authentication), and
``bimloc serve`` (remote, through its SPARQL and Graph Store endpoints).

Each test runs on all of them and checks what layers above rely on: typed results per query form,
bindings as terms, pattern scans, the write paths, the generation and the commit marker."""

from __future__ import annotations

from collections.abc import Iterator

import pyoxigraph as ox
import pytest

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.query.geosparql import GeoSparqlStore
from bimloc.query.results import evaluate
from bimloc.query.store import EmbeddedStore, GraphStore

G1, G2 = "urn:contract:g1", "urn:contract:g2"
SUBJECT = "urn:contract:model"
LABEL = ox.NamedNode(ontology.RDFS + "label")


@pytest.fixture(scope="module")
def fuseki_basic() -> Iterator[object]:
    """A second Fuseki that wants HTTP Basic credentials on every request."""
    from bimloc.query.fuseki import Fuseki, FusekiConfig, missing_tools

    if missing_tools():
        pytest.skip(f"Fuseki needs {' and '.join(missing_tools())} on PATH")
    with Fuseki(FusekiConfig(basic_user="alice", basic_password="wonder land")) as server:
        yield server


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    from test_query_server import running

    from bimloc.query.server import ServerConfig

    store = EmbeddedStore(tmp_path_factory.mktemp("served") / "store")
    with running(store, ServerConfig(update_token="contract-token")) as (url, _ep):
        yield f"{url}/sparql"


@pytest.fixture(params=["embedded", "geosparql", "remote", "remote-explicit-basic", "served"])
def store(request: pytest.FixtureRequest, tmp_path) -> Iterator[GraphStore]:
    from bimloc.query.remote import RemoteConfig, RemoteStore

    if request.param == "remote":
        s: GraphStore = RemoteStore(request.getfixturevalue("fuseki").url)
    elif request.param == "remote-explicit-basic":
        base = request.getfixturevalue("fuseki_basic").url
        # URLs no derivation gives (Fuseki's /sparql alias), under a location that names none of them
        cfg = RemoteConfig(
            query_url=f"{base}/sparql",
            update_url=f"{base}/update",
            graph_store_url=f"{base}/data",
            auth="basic",
            username="alice",
        )
        s = RemoteStore("http://unused.invalid/ds", cfg=cfg, password="wonder land")
    elif request.param == "served":
        s = RemoteStore(request.getfixturevalue("served"), update_token="contract-token")
    elif request.param == "geosparql":
        s = GeoSparqlStore(EmbeddedStore(None))
    else:
        s = EmbeddedStore(tmp_path / "store")
    s.update(f"DROP SILENT GRAPH <{G1}> ; DROP SILENT GRAPH <{G2}>")
    s.update(f"DELETE WHERE {{ GRAPH <{ontology.CATALOG_GRAPH}> {{ <{SUBJECT}> ?p ?o }} }}")
    yield s
    s.update(f"DROP SILENT GRAPH <{G1}> ; DROP SILENT GRAPH <{G2}>")
    s.update(f"DELETE WHERE {{ GRAPH <{ontology.CATALOG_GRAPH}> {{ <{SUBJECT}> ?p ?o }} }}")
    s.close()


def nt(*labels: str) -> bytes:
    return "".join(f'<urn:contract:s{i}> <{LABEL.value}> "{x}" .\n' for i, x in enumerate(labels)).encode()


def labels(store: GraphStore, graph: str) -> list[str]:
    rows = store.select(
        "SELECT ?l ?g WHERE { GRAPH ?g { ?s ?p ?l } } ORDER BY ?l", {"g": ox.NamedNode(graph)}
    )
    return [r["l"].value for r in rows]


def test_each_query_form_has_its_own_typed_method(store: GraphStore) -> None:
    store.load(nt("a", "b"), ox.RdfFormat.N_TRIPLES, G1)
    assert labels(store, G1) == ["a", "b"]
    assert store.ask("ASK { GRAPH ?g { ?s ?p 'a' } }", {"g": ox.NamedNode(G1)}) is True
    triples = store.construct(f"CONSTRUCT {{ ?s ?p ?o }} WHERE {{ GRAPH <{G1}> {{ ?s ?p ?o }} }}")
    assert sorted(t.object.value for t in triples) == ["a", "b"]
    assert all(isinstance(t, ox.Triple) for t in triples)
    with pytest.raises(BimlocError, match="expected a SELECT query, got ASK"):
        store.select("ASK { ?s ?p ?o }")
    with pytest.raises(BimlocError, match="expected a ASK query, got SELECT"):
        store.ask("SELECT * WHERE { ?s ?p ?o }")


def test_a_bound_value_is_a_term_never_syntax(store: GraphStore) -> None:
    store.load(nt("a"), ox.RdfFormat.N_TRIPLES, G1)
    hostile = ox.Literal(f'x" }} }} ; DROP GRAPH <{G1}> ; #')
    assert store.select("SELECT ?s ?l WHERE { ?s ?p ?l }", {"l": hostile}) == []
    store.update(
        f"INSERT {{ GRAPH <{G1}> {{ <urn:contract:x> <{LABEL.value}> ?l }} }} WHERE {{}}", {"l": hostile}
    )
    assert labels(store, G1) == ["a", hostile.value]


def test_pattern_scans_and_writes(store: GraphStore) -> None:
    before = store.generation
    store.add_quads([ox.Quad(ox.NamedNode("urn:contract:q"), LABEL, ox.Literal("q"), ox.NamedNode(G2))])
    found = list(store.quads(None, LABEL, ox.Literal("q"), ox.NamedNode(G2)))
    assert found == [ox.Quad(ox.NamedNode("urn:contract:q"), LABEL, ox.Literal("q"), ox.NamedNode(G2))]
    assert list(store.quads(ox.NamedNode("urn:contract:q"), None, None, ox.NamedNode(G1))) == []
    if before is None:
        assert store.generation is None  # another process may write: no counter to trust
    else:
        assert store.generation > before


def test_a_retried_batch_is_stored_once(store: GraphStore) -> None:
    # a blank node is a new node at every parse: set semantics alone would store it twice
    from bimloc.query import batch

    bid = batch.new_id()

    def sent() -> list[ox.Quad]:  # what the receiving end parses from each attempt
        return [ox.Quad(ox.BlankNode(), LABEL, ox.Literal("once"), ox.NamedNode(G2))]

    assert store.add_quads(sent(), bid) is True
    store.add_quads(sent(), bid)  # the client never saw the first answer and sends it again
    assert labels(store, G2) == ["once"]
    recorded = list(store.quads(batch.batch_node(bid), None, None, batch.BATCH_GRAPH))
    assert len([q for q in recorded if q.object == batch.WRITE_BATCH]) == 1


def test_replace_graphs_swaps_all_and_leaves_no_staging(store: GraphStore) -> None:
    store.load(nt("old"), ox.RdfFormat.N_TRIPLES, G1)
    store.replace_graphs({G1: nt("new1"), G2: nt("new2")})
    assert labels(store, G1) == ["new1"] and labels(store, G2) == ["new2"]
    graphs = {r["g"].value for r in store.select("SELECT DISTINCT ?g WHERE { GRAPH ?g { ?s ?p ?o } }")}
    assert not any(g.startswith("urn:bimloc:staging:") for g in graphs)


def test_commit_lists_the_subject_with_its_latest_graphs(store: GraphStore) -> None:
    complete = ox.NamedNode(ontology.COMPLETE)
    entry = f'<{SUBJECT}> <{complete.value}> "true"^^<{ontology.XSD}boolean> .\n'.encode()
    listed = f"ASK {{ GRAPH <{ontology.CATALOG_GRAPH}> {{ <{SUBJECT}> <{complete.value}> true }} }}"
    first = store.commit(SUBJECT, {G1: nt("first")}, entry)
    assert store.ask(listed) and labels(store, G1) == ["first"]
    second = store.commit(SUBJECT, {G1: nt("second", "more")}, entry)
    assert labels(store, G1) == ["more", "second"]
    assert (first, second) in (("bulk", "diff"), ("remote", "remote"))
    pending = ox.NamedNode(ontology.PENDING_GRAPH)
    assert list(store.quads(None, pending, None, None)) == []


@pytest.mark.parametrize(
    ("query", "fmt", "kind"),
    [
        ("SELECT ?l WHERE { GRAPH <urn:contract:g1> { ?s ?p ?l } } ORDER BY ?l", "json", "solutions"),
        ("ASK { GRAPH <urn:contract:g1> { ?s ?p 'b' } }", "xml", "boolean"),
        ("CONSTRUCT { ?s ?p ?l } WHERE { GRAPH <urn:contract:g1> { ?s ?p ?l } }", "nt", "graph"),
    ],
)
def test_streamed_results_serialise_alike(store: GraphStore, query: str, fmt: str, kind: str) -> None:
    store.load(nt("a", "b"), ox.RdfFormat.N_TRIPLES, G1)
    ser = evaluate(store, query, fmt)
    assert ser.kind == kind
    if kind == "solutions":
        assert ser.count == 2 and b'"a"' in ser.data and b'"b"' in ser.data
    elif kind == "boolean":
        assert b"<boolean>true</boolean>" in ser.data
    else:
        assert ser.count == 2 and len(list(ox.parse(ser.data, ox.RdfFormat.N_TRIPLES))) == 2


def test_a_remote_commit_is_one_transaction(fuseki, monkeypatch: pytest.MonkeyPatch) -> None:
    """Graphs and catalog entry go in one update request; when the endpoint fails it anywhere
    (here: one more operation, run once the new data is in, that fails: ADD from a graph that
    does not exist), nothing of it stays."""
    from bimloc.query.remote import RemoteStore

    s = RemoteStore(fuseki.url)
    label = f"<{SUBJECT}> <{LABEL.value}>"
    s.commit(SUBJECT, {G1: nt("old1"), G2: nt("old2")}, f'{label} "old" .\n'.encode())
    sent: list[str] = []
    send = s.update

    def failing_at_the_end(text: str, bindings=None) -> None:
        sent.append(text)
        send(f"{text} ;\nADD <urn:contract:absent> TO <{G1}>", bindings)

    monkeypatch.setattr(s, "update", failing_at_the_end)
    try:
        with pytest.raises(BimlocError, match="HTTP"):
            s.commit(SUBJECT, {G1: nt("new1"), G2: nt("new2")}, f'{label} "new" .\n'.encode())
        assert len(sent) == 1
        assert labels(s, G1) == ["old1"] and labels(s, G2) == ["old2"]
        entry = s.select(
            f"SELECT ?l WHERE {{ GRAPH <{ontology.CATALOG_GRAPH}> {{ <{SUBJECT}> ?p ?l }} }}"
        )
        assert [r["l"].value for r in entry] == ["old"]
    finally:
        send(f"DROP SILENT GRAPH <{G1}> ; DROP SILENT GRAPH <{G2}>")
        send(f"DELETE WHERE {{ GRAPH <{ontology.CATALOG_GRAPH}> {{ <{SUBJECT}> ?p ?o }} }}")
        s.close()


def test_basic_credentials_go_with_every_request(fuseki_basic) -> None:
    from bimloc.query.remote import RemoteConfig, RemoteStore

    cfg = RemoteConfig(auth="basic", username="alice")
    with pytest.raises(BimlocError, match="HTTP 401"):
        RemoteStore(fuseki_basic.url, cfg=cfg, password="wrong").ask("ASK {}")
    assert RemoteStore(fuseki_basic.url, cfg=cfg, password="wonder land").ask("ASK {}") is True


def test_serve_takes_only_a_store_whose_writes_record_a_batch_id(tmp_path) -> None:
    # the Graph Store routes pass an Idempotency-Key to update/load/replace_graphs
    import types

    from bimloc.query.remote import RemoteStore
    from bimloc.query.server import Endpoint, ServerConfig
    from bimloc.query.store import OwnedStore

    embedded = EmbeddedStore(tmp_path / "store")
    try:
        assert isinstance(embedded, OwnedStore) and isinstance(GeoSparqlStore(embedded), OwnedStore)
        assert not isinstance(RemoteStore("http://127.0.0.1:9/ds"), OwnedStore)
        on_disk = types.SimpleNamespace(location=embedded.location, read_only=False, generation=0)
        with pytest.raises(BimlocError, match="owns read-write"):
            Endpoint(on_disk, ServerConfig())  # type: ignore[arg-type]
    finally:
        embedded.close()


@pytest.mark.parametrize("wrapped", [False, True], ids=["embedded", "geosparql"])
def test_a_group_of_batches_is_one_write_each_batch_once(tmp_path, wrapped: bool) -> None:
    """What ``bimloc serve`` commits for the association batches waiting together: one
    transaction, a batch recorded before or repeated in the group skipped, each said so."""
    from bimloc.query import batch

    inner = EmbeddedStore(tmp_path / "store")
    store = GeoSparqlStore(inner) if wrapped else inner
    try:

        def quads(label: str) -> list[ox.Quad]:
            return [ox.Quad(ox.BlankNode(), LABEL, ox.Literal(label), ox.NamedNode(G1))]

        assert store.add_quads(quads("before"), "group.0") is True
        before = store.generation
        group = [
            (quads("before"), "group.0"),
            (quads("a"), "group.1"),
            (quads("b"), "group.2"),
            (quads("a"), "group.1"),
        ]
        assert store.add_batches(group) == [False, True, True, False]
        assert store.generation == before + 1  # one write for the whole group
        assert labels(store, G1) == ["a", "b", "before"]
        for i in range(3):
            recorded = list(
                store.quads(batch.batch_node(f"group.{i}"), batch.RDF_TYPE, None, batch.BATCH_GRAPH)
            )
            assert len(recorded) == 1
        assert store.add_batches(group) == [False] * 4
        assert store.generation == before + 1
    finally:
        store.close()
