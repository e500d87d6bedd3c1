"""A switch is not queued behind the fleet's association batches (issue 17): the endpoint's
writes wait by priority, map writes first (:mod:`bimloc.query.writes`); association batches
waiting together are committed in one group, each still stored once."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import httpx
import pyoxigraph as ox
import pytest
from test_query_server import AUTH, TOKEN, running, sample_store

from bimloc import ontology
from bimloc.query.follow import wait_until
from bimloc.query.server import ServerConfig
from bimloc.query.writes import BULK, URGENT, Grouped, WriteQueue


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
                assert wait_until(lambda: ep.batches.waiting() == 2, 30)  # one group write queued
                switch = pool.submit(update)
                assert wait_until(lambda: ep.writes.waiting() == 2, 30)
            first.result(60), switch.result(60)
            later = [f.result(60) for f in queued]
        committed = next(c.generation for c in ep.changes.after(0) or [] if c.kind == "update")
        assert all(committed < g for g in later)


def test_waiting_batches_are_committed_in_one_group_and_a_bad_one_fails_alone() -> None:
    q, released, calls = WriteQueue(), False, []
    gate = q.submit(lambda: wait_until(lambda: released, 30), BULK)
    assert wait_until(lambda: q.taken == 1, 30)

    def commit(items: list[str]) -> list[str]:
        calls.append(list(items))
        if "bad" in items:
            raise ValueError("a bad item")
        return [f"ok {i}" for i in items]

    grouped = Grouped(q, commit)
    futs = [grouped.submit(i) for i in ("a", "b", "c")]
    released = True
    gate.result(30)
    assert [f.result(30) for f in futs] == ["ok a", "ok b", "ok c"]
    assert calls == [["a", "b", "c"]]
    released = False
    gate = q.submit(lambda: wait_until(lambda: released, 30), BULK)
    assert wait_until(lambda: q.taken == 3, 30)
    futs = [grouped.submit(i) for i in ("d", "bad", "e")]
    released = True
    assert futs[0].result(30) == "ok d" and futs[2].result(30) == "ok e"
    with pytest.raises(ValueError, match="a bad item"):
        futs[1].result(30)
    assert calls[1:] == [["d", "bad", "e"], ["d"], ["bad"], ["e"]]
    q.close()


def test_batches_queued_on_serve_commit_together_each_once(tmp_path) -> None:
    store = sample_store(tmp_path)
    run = ontology.run_graph("grouped")
    with running(store, ServerConfig(update_token=TOKEN)) as (url, ep):

        def batch(i: int, batch_id: str) -> bool:
            q = ox.Quad(ox.NamedNode(f"urn:g{i}"), ox.NamedNode("urn:p"), ox.Literal(i), ox.NamedNode(run))
            r = httpx.post(
                f"{url}/api/batch",
                params={"id": batch_id},
                content=ox.serialize([q], format=ox.RdfFormat.N_QUADS),
                headers={"Content-Type": "application/n-quads", **AUTH},
                timeout=60,
            )
            assert r.status_code == 200, r.text
            return r.json()["applied"]

        with ThreadPoolExecutor(4) as pool:
            with ep.write_lock:
                first = pool.submit(batch, 0, "grouped.0")
                assert wait_until(lambda: ep.writes.taken == 1, 30)
                # two batches and a retry of the second, waiting together
                waiting = [pool.submit(batch, i, f"grouped.{i}") for i in (1, 2)]
                assert wait_until(lambda: ep.batches.waiting() == 2, 30)
                waiting.append(pool.submit(batch, 2, "grouped.2"))
                assert wait_until(lambda: ep.batches.waiting() == 3, 30)
            assert first.result(60) is True
            assert sorted(f.result(60) for f in waiting) == [False, True, True]
        assert ep.batches.groups == 2
        g = ox.NamedNode(run)
        assert len(list(store.quads(None, ox.NamedNode("urn:p"), None, g))) == 3
        assert all(store.batch_applied(f"grouped.{i}") for i in range(3))
