"""Issue 11's findings against a live ``bimloc serve``: one regression test per finding, with
the issue's acceptance figures (1 s, 2 s) and no tighter timing than those."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from security_util import AUTH, RUNAWAY, Live, canary, cpu_seconds, make_store, seccomp_mode, serving, tree


def reproducer(url: str) -> str:
    """Finding 1: pyoxigraph reads ``<`` as less-than, then SERVICE, then a comment."""
    return f"SELECT * WHERE {{ BIND(1 AS ?x) BIND(2 AS ?y) FILTER(?x<?y)SERVICE#>\n<{url}>{{ ?s ?p ?o }} }}"


@pytest.fixture(scope="module")
def live(tmp_path_factory) -> Iterator[Live]:
    store = make_store(tmp_path_factory.mktemp("sec") / "store")
    with serving(store, "timeout_s = 2.0\nheader_timeout_s = 1.0\nworkers = 2") as srv:
        yield srv


def test_every_serve_process_has_the_network_block(live: Live) -> None:
    pids = tree(live.proc.pid)
    assert len(pids) >= 3  # the server, the workers' fork server, the workers
    assert all(seccomp_mode(p) == 2 for p in pids), [(p, seccomp_mode(p)) for p in pids]


def test_the_canary_itself_is_reached_by_an_unprotected_pyoxigraph() -> None:
    """Control: without the endpoint, the reproducer does make pyoxigraph connect."""
    with canary() as c:
        code = f"import pyoxigraph as ox\ntry:\n  list(ox.Store().query({reproducer(c.url)!r}))\nexcept Exception:\n  pass"
        subprocess.run([sys.executable, "-c", code], timeout=60, check=True)
        assert c.settle()


def test_ssrf_reproducers_reach_nothing(live: Live) -> None:
    with canary() as c:
        q = reproducer(c.url)
        update = (
            "INSERT { ?s ?p ?o } WHERE { BIND(1 AS ?x) BIND(2 AS ?y) FILTER(?x<?y)SERVICE#>\n"
            f"<{c.url}>{{ ?s ?p ?o }} }}"
        )
        answers = [
            httpx.get(live.sparql, params={"query": q}),
            httpx.post(live.sparql, data={"query": q}),
            httpx.post(live.sparql, data={"query": q}, headers={"Origin": "http://evil.example"}),
            httpx.post(live.sparql, content=q, headers={"Content-Type": "application/sparql-query"}),
            httpx.post(live.sparql, data={"update": update}, headers=AUTH),
            httpx.post(
                live.sparql, content=update, headers={**AUTH, "Content-Type": "application/sparql-update"}
            ),
            httpx.post(
                live.sparql, data={"update": update}, headers={**AUTH, "Origin": "http://evil.example"}
            ),
            httpx.post(live.sparql, data={"update": f"LOAD <{c.url}>"}, headers=AUTH),
            httpx.get(live.sparql, params={"query": f"ASK {{ SERVICE SILENT <{c.url}> {{ ?s ?p ?o }} }}"}),
        ]
        assert c.settle(0.5) == []
    assert all(400 <= r.status_code < 500 for r in answers), [(r.status_code, r.text) for r in answers]
    assert answers[2].status_code == 403  # a foreign page's form
    assert "SERVICE" in answers[0].text and "disabled" in answers[0].text


def test_deep_nesting_then_ask_within_a_second(live: Live) -> None:
    r = httpx.get(live.sparql, params={"query": "ASK " + "{" * 5000 + "}" * 5000}, timeout=30)
    assert r.status_code == 400 and "nested" in r.text
    t0 = time.monotonic()
    ok = httpx.get(live.sparql, params={"query": "ASK {}"}, timeout=30)
    assert ok.status_code == 200 and time.monotonic() - t0 < 1.0
    assert live.proc.poll() is None


def test_root_answers_within_a_second_while_a_20kb_body_is_handled(live: Live) -> None:
    body = "SELECT * WHERE { " + "a." * 10_000 + " }"  # the quadratic lexer's worst case
    result: dict[str, httpx.Response] = {}
    t = threading.Thread(
        target=lambda: result.setdefault(
            "q",
            httpx.post(
                live.sparql, content=body, headers={"Content-Type": "application/sparql-query"}, timeout=30
            ),
        )
    )
    t.start()
    time.sleep(0.05)
    t0 = time.monotonic()
    root = httpx.get(f"{live.base}/", timeout=30)
    took = time.monotonic() - t0
    t.join(30)
    assert root.status_code == 200 and took < 1.0
    assert 400 <= result["q"].status_code < 600


def test_runaway_queries_leave_the_cpu_idle_within_two_seconds(live: Live) -> None:
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        futs = [pool.submit(httpx.get, live.sparql, params={"query": RUNAWAY}, timeout=60) for _ in range(2)]
        answers = [f.result() for f in futs]
    answered = time.monotonic()
    # each runaway is stopped by a limit (503): the time limit, or on a fast machine the worker's
    # memory cap first (the worker replaced); either way nothing may keep running after it
    for r in answers:
        assert r.status_code == 503, r.text
    time.sleep(max(answered + 2.0 - time.monotonic(), 0))
    c0 = cpu_seconds(live.proc.pid)
    time.sleep(1.0)
    used = cpu_seconds(live.proc.pid) - c0
    assert used < 0.2, f"the server's processes used {used:.2f} s CPU in the second after"
    assert httpx.get(live.sparql, params={"query": "ASK {}"}, timeout=30).status_code == 200


def test_unfinished_headers_are_cut_off(live: Live) -> None:
    host, port = live.base.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=10) as s:
        s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        t0 = time.monotonic()
        assert s.recv(100) == b""  # closed by the server
        assert time.monotonic() - t0 < 5


def test_headers_on_every_response_and_the_host_allow_list(live: Live) -> None:
    for path in (
        "/",
        "/web/index.html",
        "/web/app.js",
        "/api/storeys",
        "/sparql?query=ASK%20%7B%7D",
        "/nope",
    ):
        r = httpx.get(f"{live.base}{path}")
        assert r.headers["x-content-type-options"] == "nosniff", path
        assert "default-src 'none'" in r.headers["content-security-policy"], path
    assert httpx.get(f"{live.base}/", headers={"Host": "rebound.example:7878"}).status_code == 400
    assert (
        httpx.get(f"{live.base}/", headers={"Host": f"localhost:{live.base.rsplit(':', 1)[1]}"}).status_code
        == 200
    )


def test_no_store_path_in_errors_without_the_token(live: Live) -> None:
    path = str(Path(live.store).resolve())
    r = httpx.get(f"{live.base}/api/near", params={"storey": "nope", "x": 0, "y": 0})
    assert (
        r.status_code == 400
        and "no storey" in r.text
        and path not in r.text
        and str(live.store) not in r.text
    )
    mine = httpx.get(f"{live.base}/api/near", params={"storey": "nope", "x": 0, "y": 0}, headers=AUTH)
    assert mine.status_code == 400 and str(live.store) in mine.text


@pytest.mark.parametrize("body", [b"\xff\xfe{}", b"[" * 50_000 + b"]" * 50_000, b'{"features": ' * 30_000])
def test_bad_json_bodies_get_a_clean_400(live: Live, body: bytes) -> None:
    r = httpx.post(
        f"{live.base}/api/features/disable",
        content=body,
        headers={**AUTH, "Content-Type": "application/json"},
    )
    assert r.status_code == 400, r.text
