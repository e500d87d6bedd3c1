"""A switch is not queued behind the fleet's association batches (issue 17): the endpoint's
writes wait by priority, map writes first (:mod:`bimloc.query.writes`)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import httpx
import pyoxigraph as ox
from test_query_server import AUTH, TOKEN, running, sample_store

from bimloc import ontology
from bimloc.query.follow import wait_until
from bimloc.query.server import ServerConfig
from bimloc.query.writes import BULK, URGENT, WriteQueue


def test_urgent_writes_go_before_queued_bulk_ones() -> None:
    q, order, released = WriteQueue(), [], False
    gate = q.submit(lambda: wait_until(lambda: released, 30) and order.append("gate"), BULK)
    assert wait_until(lambda: q.taken == 1, 30)
    futs = [q.submit(lambda i=i: order.append(f"bulk{i}"), BULK) for i in range(3)]
    futs.append(q.submit(lambda: order.append("urgent"), URGENT))
    released = True
    for f in [gate, *futs]:
        f.result(30)
    assert order == ["gate", "urgent", "bulk0", "bulk1", "bulk2"]
    q.close()


def test_a_switch_on_serve_commits_before_batches_queued_ahead_of_it(tmp_path) -> None:
    store = sample_store(tmp_path)
    run = ontology.run_graph("writes")
    with running(store, ServerConfig(update_token=TOKEN)) as (url, ep):

        def batch(i: int) -> int:
            q = ox.Quad(ox.NamedNode(f"urn:a{i}"), ox.NamedNode("urn:p"), ox.Literal(i), ox.NamedNode(run))
            body = ox.serialize([q], format=ox.RdfFormat.N_QUADS)
            r = httpx.post(
                f"{url}/api/batch",
                params={"id": f"writes.{i}"},
                content=body,
                headers={"Content-Type": "application/n-quads", **AUTH},
                timeout=60,
            )
            assert r.status_code == 200, r.text
            return r.json()["generation"]

        def update() -> None:
            text = "INSERT DATA { GRAPH <urn:switches> { <urn:s> <urn:p> 1 } }"
            r = httpx.post(
                f"{url}/sparql",
                content=text,
                headers={"Content-Type": "application/sparql-update", **AUTH},
                timeout=60,
            )
            assert r.status_code == 204, r.text

        with ThreadPoolExecutor(4) as pool:
            with ep.write_lock:  # the writer stops at the first write; the rest queue up
                first = pool.submit(batch, 0)
                assert wait_until(lambda: ep.writes.taken == 1, 30)
                queued = [pool.submit(batch, i) for i in (1, 2)]
                assert wait_until(lambda: ep.writes.waiting() == 2, 30)
                switch = pool.submit(update)
                assert wait_until(lambda: ep.writes.waiting() == 3, 30)
            first.result(60), switch.result(60)
            later = [f.result(60) for f in queued]
        committed = next(c.generation for c in ep.changes.after(0) or [] if c.kind == "update")
        assert all(committed < g for g in later)
