"""``bimloc serve``: SPARQL 1.1 Protocol, content negotiation, the token, limits, hostile input.

The server runs for real (uvicorn on 127.0.0.1 in a thread) and is spoken to over HTTP the way
curl, SPARQLWrapper and a browser's fetch do.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import httpx
import pyoxigraph as ox
import pytest
import uvicorn

from bimloc.query.fuseki import free_port
from bimloc.query.server import ServerConfig, create_app, negotiate
from bimloc.query.store import EmbeddedStore

SAMPLE = Path(__file__).resolve().parents[1] / "examples" / "queries" / "sample-map.trig"
TOKEN = "s3cret-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
STOREYS = "PREFIX bot: <https://w3id.org/bot#> SELECT ?s WHERE { ?s a bot:Storey } ORDER BY ?s"


@contextmanager
def running(store: EmbeddedStore, cfg: ServerConfig) -> Iterator[tuple[str, object]]:
    port = free_port()
    app = create_app(store, cfg)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}", app.state.endpoint
    finally:
        server.should_exit = True
        thread.join(timeout=10)


def sample_store(root: Path) -> EmbeddedStore:
    """The sample map in an on-disk store under ``root`` (the endpoint's workers open it)."""
    s = EmbeddedStore(root / "sample")
    s.load(SAMPLE.read_bytes(), ox.RdfFormat.TRIG)
    return s


@pytest.fixture(scope="module")
def sample(tmp_path_factory) -> Iterator[tuple[str, EmbeddedStore]]:
    store = sample_store(tmp_path_factory.mktemp("sample"))
    with running(store, ServerConfig(update_token=TOKEN, max_body_bytes=20_000)) as (url, _ep):
        yield url, store


@pytest.fixture(scope="module")
def big(tmp_path_factory) -> EmbeddedStore:
    """2,000 triples: a join of the store with itself has 4 million rows."""
    s = EmbeddedStore(tmp_path_factory.mktemp("big") / "store")
    s.add_quads(
        ox.Quad(ox.NamedNode(f"urn:s{i}"), ox.NamedNode("urn:p"), ox.Literal(i), ox.DefaultGraph())
        for i in range(2000)
    )
    return s


def test_get_query_defaults_to_sparql_json(sample) -> None:
    url, _ = sample
    r = httpx.get(f"{url}/sparql", params={"query": STOREYS})
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("application/sparql-results+json")
    assert len(r.json()["results"]["bindings"]) == 2


@pytest.mark.parametrize(
    ("accept", "ctype", "check"),
    [
        ("application/sparql-results+xml", "application/sparql-results+xml", lambda t: "<sparql" in t),
        ("text/csv", "text/csv", lambda t: t.startswith("s\r\n")),
        ("text/tab-separated-values", "text/tab-separated-values", lambda t: t.startswith("?s\n")),
        (
            "text/html,application/xhtml+xml,*/*;q=0.8",
            "application/sparql-results+json",
            lambda t: "bindings" in t,
        ),
        (
            "text/csv;q=0.5, application/sparql-results+xml",
            "application/sparql-results+xml",
            lambda t: "<sparql" in t,
        ),
    ],
)
def test_content_negotiation_for_results(sample, accept: str, ctype: str, check) -> None:
    url, _ = sample
    r = httpx.post(f"{url}/sparql", data={"query": STOREYS}, headers={"Accept": accept})
    assert r.status_code == 200 and r.headers["content-type"].startswith(ctype)
    assert check(r.text)


def test_graph_results_as_turtle_and_ntriples(sample) -> None:
    url, _ = sample
    q = "PREFIX bot: <https://w3id.org/bot#> CONSTRUCT { ?s a bot:Storey } WHERE { ?s a bot:Storey }"
    ttl = httpx.post(f"{url}/sparql", content=q, headers={"Content-Type": "application/sparql-query"})
    assert ttl.headers["content-type"].startswith("text/turtle")
    assert len(list(ox.parse(ttl.content, ox.RdfFormat.TURTLE))) == 2
    nt = httpx.get(f"{url}/sparql", params={"query": q}, headers={"Accept": "application/n-triples"})
    assert nt.headers["content-type"].startswith("application/n-triples") and len(nt.text.splitlines()) == 2
    assert httpx.get(f"{url}/sparql", params={"query": q}, headers={"Accept": "image/png"}).status_code == 406


def test_ask(sample) -> None:
    url, _ = sample
    r = httpx.get(f"{url}/sparql", params={"query": "ASK { ?s ?p ?o }"})
    assert r.json() == {"head": {}, "boolean": True}


def test_update_needs_the_token(sample) -> None:
    url, store = sample
    upd = "INSERT DATA { GRAPH <urn:t> { <urn:a> <urn:b> <urn:c> } }"
    assert httpx.post(f"{url}/sparql", data={"update": upd}).status_code == 401
    r = httpx.post(f"{url}/sparql", data={"update": upd}, headers={"Authorization": "Bearer wrong"})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    assert (
        httpx.post(f"{url}/sparql", data={"update": upd}, headers={"Authorization": TOKEN}).status_code == 401
    )
    assert not list(store.quads(None, None, None, ox.NamedNode("urn:t")))
    r = httpx.post(
        f"{url}/sparql", content=upd, headers={**AUTH, "Content-Type": "application/sparql-update"}
    )
    assert r.status_code == 204
    assert len(list(store.quads(None, None, None, ox.NamedNode("urn:t")))) == 1
    assert httpx.get(f"{url}/sparql", params={"update": upd}).status_code == 405


def test_read_only_without_a_token(tmp_path: Path) -> None:
    with running(sample_store(tmp_path), ServerConfig()) as (url, _):
        r = httpx.post(f"{url}/sparql", data={"update": "CLEAR ALL"}, headers=AUTH)
        assert r.status_code == 403 and "read-only" in r.text
        r = httpx.post(f"{url}/api/features/disable", json={"class": "IfcWall"}, headers=AUTH)
        assert r.status_code == 403


@pytest.mark.parametrize(
    "text",
    [
        "SELECT * WHERE { SERVICE <http://127.0.0.1:9/sparql> { ?s ?p ?o } }",
        "SELECT * WHERE { \\u0053ERVICE <http://127.0.0.1:9/sparql> { ?s ?p ?o } }",
    ],
)
def test_service_is_refused(sample, text: str) -> None:
    url, _ = sample
    r = httpx.get(f"{url}/sparql", params={"query": text})
    assert r.status_code == 400 and "SERVICE" in r.text


@pytest.mark.parametrize(
    ("update", "word"),
    [
        ("LOAD <file:///etc/passwd> INTO GRAPH <urn:x>", "LOAD"),
        ("INSERT { ?s ?p ?o } WHERE { SERVICE <http://127.0.0.1:9/> { ?s ?p ?o } }", "SERVICE"),
    ],
)
def test_load_and_service_in_updates_are_refused_even_with_the_token(sample, update: str, word: str) -> None:
    url, _ = sample
    r = httpx.post(f"{url}/sparql", data={"update": update}, headers=AUTH)
    assert r.status_code == 400 and f"{word} " in r.text and "disabled" in r.text


def test_words_inside_strings_and_iris_are_not_keywords(sample) -> None:
    url, _ = sample
    q = 'SELECT ?x WHERE { VALUES ?x { "SERVICE" <urn:LOAD> } }'
    assert httpx.get(f"{url}/sparql", params={"query": q}).status_code == 200


def test_syntax_error_names_line_and_column(sample) -> None:
    url, _ = sample
    r = httpx.post(f"{url}/sparql", data={"query": "SELECT ?s\nWHERE { ?s ?p }"})
    assert r.status_code == 400
    assert r.text.startswith("SPARQL syntax error at line 2, column ")


def test_oversized_body_is_refused(sample) -> None:
    url, _ = sample
    big_query = "SELECT * WHERE { ?s ?p ?o } #" + "x" * 30_000
    r = httpx.post(f"{url}/sparql", content=big_query, headers={"Content-Type": "application/sparql-query"})
    assert r.status_code == 413

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted while streaming
        for _ in range(30):
            yield b"#" + b"x" * 999

    r = httpx.post(f"{url}/sparql", content=chunks(), headers={"Content-Type": "application/sparql-query"})
    assert r.status_code == 413


def _gone(pid: int, limit: float = 10) -> bool:
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_runaway_streaming_query_is_stopped_at_the_time_limit(big) -> None:
    with running(big, ServerConfig(timeout_s=0.5, max_results=10**9, workers=1)) as (url, ep):
        [pid] = ep.pool.pids()
        t0 = time.monotonic()
        r = httpx.get(f"{url}/sparql", params={"query": "SELECT * WHERE { ?a ?b ?c . ?d ?e ?f }"}, timeout=30)
        took = time.monotonic() - t0
        assert r.status_code == 503 and "time limit of 0.5 s" in r.text
        assert took < 3
        assert _gone(pid)  # killed, not left running


def test_result_size_limit(big) -> None:
    with running(big, ServerConfig(max_results=1000)) as (url, _):
        r = httpx.get(f"{url}/sparql", params={"query": "SELECT * WHERE { ?a ?b ?c . ?d ?e ?f }"}, timeout=30)
        assert r.status_code == 422 and "more than 1000 rows" in r.text
        ok = httpx.get(f"{url}/sparql", params={"query": "SELECT * WHERE { ?a ?b ?c } LIMIT 1000"})
        assert ok.status_code == 200 and len(ok.json()["results"]["bindings"]) == 1000


def test_query_without_early_rows_is_killed_at_the_deadline(big) -> None:
    """A COUNT over 4M rows yields nothing until it is done: at the deadline the client gets
    503 and the worker running it is killed, then replaced; the next query is answered."""
    count = "SELECT (COUNT(*) AS ?n) WHERE { ?a ?b ?c . ?d ?e ?f FILTER(?c < ?f) }"
    with running(big, ServerConfig(timeout_s=0.3, workers=1)) as (url, ep):
        [pid] = ep.pool.pids()
        t0 = time.monotonic()
        r = httpx.get(f"{url}/sparql", params={"query": count}, timeout=30)
        assert r.status_code == 503 and "time limit" in r.text
        assert time.monotonic() - t0 < 1.5
        assert _gone(pid)
        deadline = time.monotonic() + 10
        while not ep.pool.pids() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ep.pool.replaced == 1 and len(ep.pool.pids()) == 1 and ep.pool.pids() != [pid]
        ok = httpx.get(f"{url}/sparql", params={"query": "ASK {}"}, timeout=30)
        assert ok.status_code == 200


def test_a_crashed_worker_costs_its_query_only(big) -> None:
    """A worker killed by SIGSEGV mid-query (what a parser stack overflow does): that query
    gets 500, the worker is replaced, the map routes and the next query are answered."""
    import signal

    count = "SELECT (COUNT(*) AS ?n) WHERE { ?a ?b ?c . ?d ?e ?f FILTER(?c < ?f) }"
    with running(big, ServerConfig(timeout_s=20, workers=1)) as (url, ep):
        [pid] = ep.pool.pids()
        with ThreadPoolExecutor(1) as pool:
            pending = pool.submit(httpx.get, f"{url}/sparql", params={"query": count}, timeout=30)
            time.sleep(0.5)
            assert httpx.get(f"{url}/api/storeys", timeout=5).status_code == 200
            os.kill(pid, signal.SIGSEGV)
            r = pending.result()
        assert r.status_code == 500 and "SIGSEGV" in r.text and "replaced" in r.text
        assert httpx.get(f"{url}/sparql", params={"query": "ASK {}"}, timeout=30).status_code == 200


def test_several_clients_at_once(sample) -> None:
    url, _ = sample

    def client(i: int) -> int:
        with httpx.Client() as c:
            codes = [c.get(f"{url}/sparql", params={"query": STOREYS}).status_code for _ in range(5)]
            codes.append(
                c.get(f"{url}/api/near", params={"storey": "Level 0", "x": i % 10, "y": 1}).status_code
            )
        return sum(code == 200 for code in codes)

    with ThreadPoolExecutor(8) as pool:
        assert list(pool.map(client, range(8))) == [6] * 8


def test_api_near_storeys_and_toggle_seen_by_the_next_robot_query(sample) -> None:
    url, _ = sample
    params = {"storey": "Level 0", "x": 5, "y": 3, "radius": 0.5}
    got = httpx.get(f"{url}/api/near", params=params).json()
    assert [f["ifcClass"] for f in got["features"]] == ["IfcColumn"]
    storeys = httpx.get(f"{url}/api/storeys").json()
    assert [s["label"] for s in storeys] == ["Level 0", "Level 1"] and storeys[0]["features"] == 8
    assert httpx.post(f"{url}/api/features/disable", json={"class": "IfcColumn"}).status_code == 401
    r = httpx.post(f"{url}/api/features/disable", json={"class": "IfcColumn", "agent": "dave"}, headers=AUTH)
    assert r.status_code == 200 and len(r.json()["features"]) == 1
    assert httpx.get(f"{url}/api/near", params=params).json()["features"] == []
    state = httpx.get(f"{url}/api/features", params={"class": "IfcColumn"}).json()
    assert [s["state"] for s in state] == ["disabled"]
    r = httpx.post(f"{url}/api/features/undo", json={"activity": r.json()["activity"]}, headers=AUTH)
    assert r.status_code == 200 and r.json()["action"] == "enable"
    assert len(httpx.get(f"{url}/api/near", params=params).json()["features"]) == 1


def test_api_values_are_inert(sample) -> None:
    url, store = sample
    before = sum(1 for _ in store.quads())
    r = httpx.get(f"{url}/api/near", params={"storey": 'Level 0" } ; DROP ALL ; #', "x": 0, "y": 0})
    assert r.status_code == 400 and "no storey" in r.text
    assert (
        httpx.get(f"{url}/api/near", params={"storey": "Level 0", "x": "1) } #", "y": 0}).status_code == 400
    )
    r = httpx.post(
        f"{url}/api/features/disable",
        json={"class": 'IfcWall" } ; DROP ALL ; #', "features": []},
        headers=AUTH,
    )
    assert r.status_code == 200 and r.json()["features"] == []
    r = httpx.post(
        f"{url}/api/features/disable", json={"features": ["urn:a> } ; DROP ALL ; #"]}, headers=AUTH
    )
    assert r.status_code == 400 and "not an IRI" in r.text
    assert sum(1 for _ in store.quads()) == before


def test_cors_is_off_unless_asked(sample, tmp_path: Path) -> None:
    url, _ = sample
    r = httpx.get(f"{url}/sparql", params={"query": "ASK {}"}, headers={"Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in r.headers and r.status_code == 403
    cfg = ServerConfig(cors_origins=("http://localhost:8000",))
    with running(sample_store(tmp_path), cfg) as (url2, _):
        pre = httpx.options(
            f"{url2}/sparql",
            headers={"Origin": "http://localhost:8000", "Access-Control-Request-Method": "POST"},
        )
        assert pre.status_code == 200
        assert pre.headers["access-control-allow-origin"] == "http://localhost:8000"
        other = httpx.get(
            f"{url2}/sparql", params={"query": "ASK {}"}, headers={"Origin": "http://evil.example"}
        )
        assert "access-control-allow-origin" not in other.headers


def test_config_from_toml(tmp_path: Path) -> None:
    f = tmp_path / "serve.toml"
    f.write_text('[serve]\nport = 9999\ntimeout_s = 2.5\ncors_origins = ["http://a"]\n')
    cfg = ServerConfig.from_toml(f)
    assert (cfg.port, cfg.timeout_s, cfg.cors_origins, cfg.host) == (9999, 2.5, ("http://a",), "127.0.0.1")
    f.write_text("[serve]\nprot = 1\n")
    with pytest.raises(Exception, match="unknown"):
        ServerConfig.from_toml(f)


def test_negotiate_prefers_quality_then_order() -> None:
    table = {"a/x": "x", "a/y": "y"}
    assert negotiate("a/y;q=0.9, a/x", table, "x") == "x"
    assert negotiate("a/y, a/x", table, "x") == "y"
    assert negotiate("*/*", table, "y") == "y"


def test_bimloc_serve_command_end_to_end(tmp_path: Path) -> None:
    """The real command: binds loopback by default, token from the environment."""
    d = tmp_path / "store"
    s = EmbeddedStore(d)
    s.load(SAMPLE.read_bytes(), ox.RdfFormat.TRIG)
    s.close()
    port = free_port()
    exe = str(Path(sys.executable).with_name("bimloc"))
    env = {**os.environ, "BIMLOC_UPDATE_TOKEN": TOKEN}
    proc = subprocess.Popen(
        [exe, "serve", "--store", str(d), "--port", str(port)], env=env, stdout=subprocess.PIPE
    )
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60  # start-up imports + index build, on a loaded machine
        while True:
            try:
                r = httpx.get(f"{url}/sparql", params={"query": STOREYS})
                break
            except httpx.ConnectError:
                assert time.monotonic() < deadline and proc.poll() is None
                time.sleep(0.1)
        assert len(r.json()["results"]["bindings"]) == 2
        body = json.dumps({"features": ["https://w3id.org/bimloc/model/sample/feature/w10"]})
        r = httpx.post(
            f"{url}/api/features/disable", content=body, headers={**AUTH, "Content-Type": "application/json"}
        )
        assert r.status_code == 200 and len(r.json()["features"]) == 1
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert proc.stdout is not None and "127.0.0.1" in proc.stdout.read().decode()


def test_slow_client_is_cut_off(tmp_path: Path) -> None:
    with running(sample_store(tmp_path), ServerConfig(body_timeout_s=0.5)) as (url, _):

        def dribble() -> Iterator[bytes]:
            yield b"SELECT * "
            time.sleep(1.5)
            yield b"WHERE { ?s ?p ?o }"

        r = httpx.post(
            f"{url}/sparql", content=dribble(), headers={"Content-Type": "application/sparql-query"}
        )
        assert r.status_code == 408


def test_cli_commands_through_a_running_server(sample) -> None:
    """`--store http://.../sparql` reaches the process that owns the store; writes carry the token."""
    from bimloc.query import map as query_map
    from bimloc.query import toggle
    from bimloc.query.remote import RemoteStore

    url, store = sample
    anonymous = RemoteStore(f"{url}/sparql", update_token="")
    with pytest.raises(Exception, match="HTTP 401"):
        toggle.switch(anonymous, "disable", toggle.Selection(ifc_class="IfcColumn"))
    remote = RemoteStore(f"{url}/sparql", update_token=TOKEN)
    t = toggle.switch(remote, "disable", toggle.Selection(ifc_class="IfcColumn"), agent="hal")
    assert len(t.features) == 1
    assert query_map.near(store, "Level 0", 5, 3, 0.5) == []  # the owner's own object sees it at once
    toggle.undo(remote)
    assert len(query_map.near(remote, "Level 0", 5, 3, 0.5)) == 1


def test_a_query_past_the_memory_cap_costs_its_worker_only(tmp_path: Path) -> None:
    """An ORDER BY over a 16M-row join grows past a 900 MB address-space cap: the worker's
    allocation fails and it dies (SIGABRT), the client gets 503 naming the limit, the next query
    is answered."""
    from security_util import RUNAWAY, make_store

    store = EmbeddedStore(make_store(tmp_path / "store"))
    with running(store, ServerConfig(timeout_s=120, worker_memory_mb=900, workers=1)) as (url, ep):
        r = httpx.get(f"{url}/sparql", params={"query": RUNAWAY}, timeout=180)
        assert r.status_code == 503 and "memory limit of 900 MB" in r.text, r.text
        assert httpx.get(f"{url}/sparql", params={"query": "ASK {}"}, timeout=30).status_code == 200
        assert ep.pool.replaced == 1
