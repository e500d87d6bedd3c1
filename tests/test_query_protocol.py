"""The rest of SPARQL 1.1 on ``bimloc serve``: the Graph Store HTTP Protocol at ``/data``, the
dataset parameters of queries and updates, the service description.

Spoken to by independent clients while the server runs: SPARQLWrapper for queries, rdflib's
parsers for what comes back, plain HTTP (httpx) for the Graph Store Protocol.
"""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pyoxigraph as ox
import pytest
import rdflib
from SPARQLWrapper import JSON, POST, SPARQLWrapper
from test_query_server import AUTH, TOKEN, running, sample_store

from bimloc.query.server import ServerConfig
from bimloc.query.store import EmbeddedStore

G1, G2 = "http://example.org/g/one", "http://example.org/g/two"
HTTP = httpx.Client(timeout=60)  # generous: the tests share a loaded machine
TTL = b"@prefix ex: <http://example.org/> . ex:a ex:p 1 . ex:b ex:p 2 ."


@pytest.fixture(scope="module")
def served(tmp_path_factory) -> Iterator[tuple[str, EmbeddedStore]]:
    store = sample_store(tmp_path_factory.mktemp("protocol"))
    with running(store, ServerConfig(update_token=TOKEN)) as (url, _ep):
        yield url, store


def _values(url: str, query: str, **params: str | list[str]) -> list[str]:
    """The ``?o`` values of a SELECT sent by SPARQLWrapper, with protocol parameters."""
    sw = SPARQLWrapper(f"{url}/sparql")
    sw.setQuery(query)
    sw.setReturnFormat(JSON)
    for k, v in params.items():
        for one in [v] if isinstance(v, str) else v:
            sw.addParameter(k, one)
    out = sw.queryAndConvert()
    return sorted(b["o"]["value"] for b in out["results"]["bindings"])  # type: ignore[index]


def test_put_get_delete_a_graph_while_the_server_runs(served) -> None:
    url, _ = served
    data = f"{url}/data"
    assert (
        HTTP.put(data, params={"graph": G1}, content=TTL, headers={"Content-Type": "text/turtle"}).status_code
        == 401
    )
    r = HTTP.put(data, params={"graph": G1}, content=TTL, headers={"Content-Type": "text/turtle", **AUTH})
    assert r.status_code == 201
    # the workers' snapshot sees the write at once, over the query protocol too
    assert _values(url, f"SELECT ?o WHERE {{ GRAPH <{G1}> {{ ?s ?p ?o }} }}") == ["1", "2"]
    for accept, fmt in (
        ("text/turtle", "turtle"),
        ("application/n-triples", "nt"),
        ("application/rdf+xml", "xml"),
        ("application/ld+json", "json-ld"),
    ):
        got = HTTP.get(data, params={"graph": G1}, headers={"Accept": accept})
        assert got.status_code == 200 and got.headers["content-type"].startswith(accept), accept
        g = rdflib.Graph().parse(data=got.content, format=fmt)
        assert len(g) == 2, accept
    head = HTTP.head(data, params={"graph": G1})
    assert head.status_code == 200 and int(head.headers["content-length"]) > 0 and not head.content
    # PUT replaces; POST adds
    nt = b'<http://example.org/c> <http://example.org/p> "3" .\n'
    r = HTTP.put(
        data, params={"graph": G1}, content=nt, headers={"Content-Type": "application/n-triples", **AUTH}
    )
    assert r.status_code == 204
    r = HTTP.post(data, params={"graph": G1}, content=TTL, headers={"Content-Type": "text/turtle", **AUTH})
    assert r.status_code == 204
    assert _values(url, f"SELECT ?o WHERE {{ GRAPH <{G1}> {{ ?s ?p ?o }} }}") == ["1", "2", "3"]
    assert HTTP.delete(data, params={"graph": G1}, headers=AUTH).status_code == 204
    assert HTTP.get(data, params={"graph": G1}).status_code == 404
    assert HTTP.delete(data, params={"graph": G1}, headers=AUTH).status_code == 404


def test_a_bad_put_changes_nothing(served) -> None:
    url, _ = served
    data = f"{url}/data"
    HTTP.put(data, params={"graph": G2}, content=TTL, headers={"Content-Type": "text/turtle", **AUTH})
    broken = TTL + b" ex:c ex:p ."
    r = HTTP.put(data, params={"graph": G2}, content=broken, headers={"Content-Type": "text/turtle", **AUTH})
    assert r.status_code == 400
    assert _values(url, f"SELECT ?o WHERE {{ GRAPH <{G2}> {{ ?s ?p ?o }} }}") == ["1", "2"]
    assert (
        HTTP.put(
            data, params={"graph": G2}, content=TTL, headers={"Content-Type": "image/png", **AUTH}
        ).status_code
        == 415
    )
    assert HTTP.put(data, content=TTL, headers={"Content-Type": "text/turtle", **AUTH}).status_code == 405
    assert HTTP.get(data, params={"graph": "not an iri"}).status_code == 400


def test_default_graph_and_dataset(served) -> None:
    url, _ = served
    data = f"{url}/data"
    r = HTTP.put(data, params={"default": ""}, content=TTL, headers={"Content-Type": "text/turtle", **AUTH})
    assert r.status_code == 204
    g = rdflib.Graph().parse(data=HTTP.get(data, params={"default": ""}).content, format="turtle")
    assert len(g) == 2
    quads = b'<http://example.org/q> <http://example.org/p> "9" <http://example.org/g/q> .\n'
    r = HTTP.post(data, content=quads, headers={"Content-Type": "application/n-quads", **AUTH})
    assert r.status_code == 204
    whole = HTTP.get(data, headers={"Accept": "application/n-quads"})
    ds = ox.Dataset(ox.parse(whole.content, ox.RdfFormat.N_QUADS))
    assert any(q.graph_name == ox.NamedNode("http://example.org/g/q") for q in ds)
    assert HTTP.delete(data, params={"default": ""}, headers=AUTH).status_code == 204
    assert (
        rdflib.Graph().parse(data=HTTP.get(data, params={"default": ""}).content, format="turtle").__len__()
        == 0
    )


def test_dataset_parameters_of_queries(served) -> None:
    url, _ = served
    data = f"{url}/data"
    for g, body in ((G1, b"<http://e/s> <http://e/p> 'one' ."), (G2, b"<http://e/s> <http://e/p> 'two' .")):
        r = HTTP.put(data, params={"graph": g}, content=body, headers={"Content-Type": "text/turtle", **AUTH})
        assert r.status_code in (201, 204)
    q = "SELECT ?o WHERE { <http://e/s> <http://e/p> ?o }"
    assert _values(url, q) == ["one", "two"]  # the union default graph
    assert _values(url, q, **{"default-graph-uri": G1}) == ["one"]
    assert _values(url, q, **{"default-graph-uri": [G1, G2]}) == ["one", "two"]
    # the protocol's dataset overrides the query's FROM, and FROM alone is honoured
    assert _values(url, f"SELECT ?o FROM <{G2}> WHERE {{ <http://e/s> <http://e/p> ?o }}") == ["two"]
    from_g2 = f"SELECT ?o FROM <{G2}> WHERE {{ <http://e/s> <http://e/p> ?o }}"
    assert _values(url, from_g2, **{"default-graph-uri": G1}) == ["one"]
    named = "SELECT ?o WHERE { GRAPH ?g { <http://e/s> <http://e/p> ?o } }"
    assert _values(url, named, **{"named-graph-uri": G2}) == ["two"]
    assert _values(url, q, **{"named-graph-uri": G2}) == []  # named only: an empty default graph


def test_using_graph_uri_of_updates(served) -> None:
    url, _ = served
    data = f"{url}/data"
    HTTP.put(
        data,
        params={"graph": G1},
        content=b"<http://e/s> <http://e/p> 'one' .",
        headers={"Content-Type": "text/turtle", **AUTH},
    )
    HTTP.put(
        data,
        params={"graph": G2},
        content=b"<http://e/s> <http://e/p> 'two' .",
        headers={"Content-Type": "text/turtle", **AUTH},
    )
    sw = SPARQLWrapper(f"{url}/sparql")
    sw.setMethod(POST)
    sw.addCustomHttpHeader("Authorization", f"Bearer {TOKEN}")
    sw.setQuery("INSERT { GRAPH <http://e/out> { ?s <http://e/copy> ?o } } WHERE { ?s <http://e/p> ?o }")
    sw.addParameter("using-graph-uri", G2)
    sw.query()
    assert _values(url, "SELECT ?o WHERE { GRAPH <http://e/out> { ?s ?p ?o } }") == ["two"]
    refused = HTTP.post(
        f"{url}/sparql",
        params={"using-graph-uri": G1},
        content=f"WITH <{G1}> DELETE {{ ?s ?p ?o }} WHERE {{ ?s ?p ?o }}",
        headers={"Content-Type": "application/sparql-update", **AUTH},
    )
    assert refused.status_code == 400 and "WITH" in refused.text


def test_service_description_on_a_get_without_query(served) -> None:
    url, _ = served
    r = HTTP.get(f"{url}/sparql", headers={"Accept": "text/turtle"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/turtle")
    g = rdflib.Graph().parse(data=r.content, format="turtle")
    sd = rdflib.Namespace("http://www.w3.org/ns/sparql-service-description#")
    svc = rdflib.URIRef(f"{url}/sparql")
    assert (svc, rdflib.RDF.type, sd.Service) in g
    assert (svc, sd.supportedLanguage, sd.SPARQL11Update) in g  # a token is set
    geof = "http://www.opengis.net/def/function/geosparql/"
    assert (svc, sd.extensionFunction, rdflib.URIRef(geof + "distance")) in g
    assert HTTP.get(f"{url}/sparql", headers={"Accept": "application/rdf+xml"}).status_code == 200


def test_ingest_and_load_through_a_running_server(tmp_path, monkeypatch) -> None:
    """While `bimloc serve` owns the store, `bimloc ingest` (one update carrying the model) and
    `bimloc load` (a Graph Store POST) reach it with the token, and what they wrote is
    queryable at once; a wrong token is refused."""
    from conftest import EXAMPLE_IFC
    from hardening_util import run, served

    store = tmp_path / "owned"
    EmbeddedStore(store).close()
    ttl = tmp_path / "extra.ttl"
    ttl.write_bytes(TTL)
    with served(store, TOKEN) as sparql:
        url = sparql.rsplit("/", 1)[0]
        env = {"BIMLOC_UPDATE_TOKEN": TOKEN}
        done = run("ingest", str(EXAMPLE_IFC), "--store", sparql, env=env)
        assert done.returncode == 0, done.stderr
        done = run("load", str(ttl), "--store", sparql, "--graph", G1, env=env)
        assert done.returncode == 0, done.stderr
        storeys = _values(url, "PREFIX bot: <https://w3id.org/bot#> SELECT ?o WHERE { ?o a bot:Storey }")
        assert len(storeys) == 2
        assert _values(url, f"SELECT ?o WHERE {{ GRAPH <{G1}> {{ ?s ?p ?o }} }}") == ["1", "2"]
        refused = run(
            "load", str(ttl), "--store", sparql, "--graph", G2, env={"BIMLOC_UPDATE_TOKEN": "wrong"}
        )
        assert refused.returncode != 0 and "HTTP 401" in refused.stderr


def test_graph_store_writes_with_an_idempotency_key_apply_once(served) -> None:
    """A client that timed out sends the same write again with the same key: applied once."""
    url, _ = served
    data, g = f"{url}/data", "http://example.org/g/idem"
    count = f"SELECT (COUNT(*) AS ?o) WHERE {{ GRAPH <{g}> {{ ?s ?p ?o }} }}"

    def send(method: str, body: bytes | None, key: str) -> httpx.Response:
        headers = {"Content-Type": "text/turtle", "Idempotency-Key": key, **AUTH}
        return HTTP.request(method, data, params={"graph": g}, content=body, headers=headers)

    blank = b"@prefix ex: <http://example.org/> . [] ex:p 1 ."  # a fresh node each time it is loaded
    assert send("POST", blank, "gsp-post-1").status_code == 201
    again = send("POST", blank, "gsp-post-1")
    assert again.status_code == 200 and again.headers["idempotent-replayed"] == "true"
    assert _values(url, count) == ["1"]  # without the key, set semantics keep both blank nodes
    assert send("POST", blank, "gsp-post-2").status_code == 204
    assert _values(url, count) == ["2"]

    assert send("PUT", TTL, "gsp-put-1").status_code == 204
    HTTP.post(data, params={"graph": g}, content=blank, headers={"Content-Type": "text/turtle", **AUTH})
    assert send("PUT", TTL, "gsp-put-1").status_code == 200  # the retry does not undo the later POST
    assert _values(url, count) == ["3"]

    assert send("DELETE", None, "gsp-del-1").status_code == 204
    assert send("DELETE", None, "gsp-del-1").status_code == 200  # dropped by the first try: not 404
    assert send("PUT", TTL, "gsp-put-2").status_code == 201
    assert send("DELETE", None, "gsp-del-1").status_code == 200  # the new graph stays
    assert _values(url, count) == ["2"]
    assert send("POST", TTL, "bad key!").status_code == 400
