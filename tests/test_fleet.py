"""A fleet on one graph: robots follow the change feed, association batches are atomic and
stored once, against a live ``bimloc serve`` (issue 17)."""

from __future__ import annotations

import contextlib
import threading
import time

import httpx
import pyoxigraph as ox
import pytest
from conftest import copy_example
from hardening_util import served, served_process

from bimloc import ontology
from bimloc.query import batch
from bimloc.query import map as qmap
from bimloc.query.follow import follow, wait_until
from bimloc.query.remote import RemoteStore
from bimloc.query.store import EmbeddedStore

TOKEN = "fleet-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
G = "urn:test:fleet:g"
LABEL = ox.NamedNode(ontology.RDFS + "label")


@pytest.fixture
def store_dir(example_store_dir, tmp_path_factory):
    return copy_example(example_store_dir, tmp_path_factory)


def _base(url: str) -> str:
    return url.rsplit("/", 1)[0]


def test_a_toggle_reaches_a_following_robot_within_a_second(store_dir) -> None:
    from bimloc.localizer.config import LocalizerConfig
    from bimloc.localizer.pipeline import Localizer

    with served(store_dir, TOKEN) as url:
        rs = RemoteStore(url, update_token=TOKEN)
        storey = qmap.resolve_storey(rs, "Level 0")
        local, follower = follow(rs, storey)
        assert follower is not None and follower.connected.is_set()
        feats = qmap.storey_features(rs, storey)
        f = next(x for x in feats if x.perceivable and x.kind == "wall_face")
        c = f.geometry.centroid
        here = lambda: {x.iri for x in local(c.x, c.y, 1.0)}  # noqa: E731
        assert f.iri in here()
        robot = Localizer(local, _sensor(), ox_pose(c.x, c.y), 1.2, LocalizerConfig())
        assert f.iri in {x.iri for x in robot.query_perceivable_features_nearby(ox_pose(c.x, c.y))}

        r = httpx.post(f"{_base(url)}/api/features/disable", json={"features": [f.iri]}, headers=AUTH)
        assert r.status_code == 200, r.text
        t0 = time.monotonic()
        assert wait_until(lambda: f.iri not in here(), 1.0), "the switch did not reach the robot within 1 s"
        print(f"toggle reached the robot after {1e3 * (time.monotonic() - t0):.1f} ms")
        # the localizer's next question respects it, though the robot has not moved
        assert f.iri not in {x.iri for x in robot.query_perceivable_features_nearby(ox_pose(c.x, c.y))}

        r = httpx.post(f"{_base(url)}/api/features/undo", json={}, headers=AUTH)
        assert r.status_code == 200, r.text
        assert wait_until(lambda: f.iri in here(), 1.0)

        # a client resuming from generation 0 gets both switches again, in commit order
        with httpx.stream("GET", f"{_base(url)}/api/changes", params={"since": "0"}, timeout=5) as s:
            kinds = []
            for line in s.iter_lines():
                if line.startswith("event: "):
                    kinds.append(line[7:])
                if len(kinds) == 3:
                    break
        assert kinds == ["hello", "toggle", "toggle"]
        follower.stop()
        rs.close()


def ox_pose(x: float, y: float):
    import numpy as np

    return np.array([x, y, 0.0])


def _sensor():
    import numpy as np

    from bimloc.core.bag import Sensor, mount_from_pose

    return Sensor(mount_from_pose(0, 0, 0), -np.pi, np.pi, 0.1, 20.0)


def _blank_batch() -> bytes:
    # a blank node is a new node at every parse: only the batch id keeps a retry from doubling it
    return b"_:b <" + LABEL.value.encode() + b'> "once" <' + G.encode() + b"> .\n"


class _AnswerLost(httpx.BaseTransport):
    """Delivers the first request, then throws its answer away as a timeout would."""

    def __init__(self) -> None:
        self.inner, self.lost = httpx.HTTPTransport(), 0

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        response = self.inner.handle_request(request)
        if self.lost == 0 and request.url.path.endswith("/api/batch"):
            response.read()
            self.lost += 1
            raise httpx.ReadTimeout("answer lost", request=request)
        return response


def test_a_retried_association_batch_is_stored_once(store_dir) -> None:
    with served(store_dir, TOKEN) as url:
        bid = batch.new_id()
        for expected in (True, False):
            r = httpx.post(
                f"{_base(url)}/api/batch",
                params={"id": bid},
                content=_blank_batch(),
                headers={**AUTH, "Content-Type": "application/n-quads"},
            )
            assert r.status_code == 200, r.text
            assert r.json()["applied"] is expected
        rs = RemoteStore(url, update_token=TOKEN)
        rs.client = httpx.Client(transport=_AnswerLost())
        quads = [ox.Quad(ox.BlankNode(), LABEL, ox.Literal("twice?"), ox.NamedNode(G))]
        assert rs.add_quads(quads, "retried-1") is False  # the retry found the first attempt's record
        rows = rs.select(f"SELECT ?l WHERE {{ GRAPH <{G}> {{ ?s ?p ?l }} }} ORDER BY ?l")
        assert [r["l"].value for r in rows] == ["once", "twice?"]
        # without a token, or with a bad id, nothing is written
        r = httpx.post(f"{_base(url)}/api/batch", params={"id": "x"}, content=_blank_batch(),
                       headers={"Content-Type": "application/n-quads"})  # fmt: skip
        assert r.status_code == 401
        r = httpx.post(f"{_base(url)}/api/batch", params={"id": "a b"}, content=_blank_batch(),
                       headers={**AUTH, "Content-Type": "application/n-quads"})  # fmt: skip
        assert r.status_code == 400
        rs.close()


def test_killing_the_server_mid_batch_leaves_it_whole_or_absent(store_dir) -> None:
    n = 60_000
    quads = [
        ox.Quad(ox.NamedNode(f"urn:test:fleet:s{i}"), LABEL, ox.Literal(f"v{i}"), ox.NamedNode(G))
        for i in range(n)
    ]
    outcomes = []
    for delay in (0.8, 2.5):  # while the batch is parsed or applied; after
        with served_process(store_dir, TOKEN) as (url, proc):
            rs = RemoteStore(url, update_token=TOKEN, retries=0)
            bid = f"kill-{delay}"
            sender = threading.Thread(target=_try, args=(rs.add_quads, quads, bid), daemon=True)
            sender.start()
            time.sleep(delay)
            proc.kill()  # SIGKILL: no cleanup, whatever the server was doing
            proc.wait()
            sender.join(30)
        time.sleep(0.3)  # the workers notice their parent is gone
        st = EmbeddedStore(store_dir)
        try:
            stored = sum(1 for _ in st.quads(None, LABEL, None, ox.NamedNode(G)))
            recorded = next(iter(st.quads(batch.batch_node(bid), None, None, batch.BATCH_GRAPH)), None)
            st.update(f"DROP SILENT GRAPH <{G}>")
        finally:
            st.close()
        assert stored in (0, n), f"killed after {delay} s: {stored} of {n} quads stored"
        assert (recorded is not None) == (stored == n)
        outcomes.append("whole" if stored else "absent")
    print("outcomes:", outcomes)


def _try(fn, *args) -> None:
    with contextlib.suppress(Exception):  # the server was killed under it
        fn(*args)


def test_a_toggle_reaches_a_robot_polling_fuseki(fuseki, example_store_dir, tmp_path_factory) -> None:
    # Fuseki has no push: the robot polls the change log's counter (every 0.5 s), which the
    # switch moved in its own update; a model commit moves it too, and the robot reloads
    from bimloc.query import changes, toggle

    src = EmbeddedStore(copy_example(example_store_dir, tmp_path_factory), read_only=True)
    keep = [
        q
        for q in src.quads()
        if isinstance(q.graph_name, ox.NamedNode) and q.graph_name.value.endswith("/map")
    ]
    rs = RemoteStore(fuseki.url)
    rs.load(ox.serialize(keep, format=ox.RdfFormat.N_QUADS), ox.RdfFormat.N_QUADS)
    storey = qmap.resolve_storey(rs, "Level 0")
    local, follower = follow(rs, storey)
    assert follower is not None and follower.connected.is_set()
    f = next(x for x in qmap.storey_features(rs, storey) if x.perceivable and x.kind == "wall_face")
    c = f.geometry.centroid
    assert f.iri in {x.iri for x in local(c.x, c.y, 1.0)}
    before = changes.head(rs.select(changes.HEAD))
    t = toggle.switch(rs, "disable", toggle.Selection(iris=(f.iri,)))
    try:
        assert changes.head(rs.select(changes.HEAD)) == before + 1
        assert wait_until(lambda: f.iri not in {x.iri for x in local(c.x, c.y, 1.0)}, 3.0)
        assert local.applied[-1]["activity"] == t.activity
        assert local.applied[-1]["number"] == before + 1
        rs.update(changes.bump_update())  # what a model commit writes beside its graphs
        assert wait_until(lambda: local.applied[-1].get("kind") == "commit", 3.0)
    finally:
        toggle.undo(rs, t.activity)
        follower.stop()
        rs.close()


def test_a_follower_whose_reload_fails_keeps_following(store_dir) -> None:
    """A reload that fails (the server busy) must not end the feed thread: it connects again,
    replays the change it could not apply, and later switches still arrive."""
    with served(store_dir, TOKEN) as url:
        rs = RemoteStore(url, update_token=TOKEN)
        storey = qmap.resolve_storey(rs, "Level 0")
        local, follower = follow(rs, storey)
        assert follower is not None and follower.connected.is_set()
        real, failed = local.reload, []

        def flaky() -> None:
            if not failed:
                failed.append(1)
                raise RuntimeError("server busy")
            real()

        local.reload = flaky  # type: ignore[method-assign]
        rs.update(f"INSERT DATA {{ GRAPH <{G}> {{ <urn:x> <{LABEL.value}> 'x' }} }}")  # reloads robots
        assert wait_until(lambda: failed and follower.errors >= 1, 30)
        f = next(x for x in qmap.storey_features(rs, storey) if x.perceivable and x.kind == "wall_face")
        r = httpx.post(f"{_base(url)}/api/features/disable", json={"features": [f.iri]}, headers=AUTH)
        assert r.status_code == 200, r.text
        c = f.geometry.centroid
        assert wait_until(lambda: f.iri not in {x.iri for x in local(c.x, c.y, 1.0)}, 30)
        assert follower.thread.is_alive()
        follower.stop()
        rs.close()


def test_the_near_answer_made_from_kept_rows_is_the_json_of_fresh_rows() -> None:
    """/api/near writes each feature's row once and adds the distance per answer: the text must
    be what json.dumps writes for the rows made afresh, nearest first, ties by IRI."""
    import json

    from shapely.geometry import LineString, Point

    from bimloc.query import results
    from bimloc.query.features import MapFeature

    feats = [
        MapFeature("urn:a", "wall_face", LineString([(0, 0), (1 / 3, 2)]), "urn:e", "gid\u00e9", "IfcWall"),
        MapFeature("urn:c", "corner", Point(0.7, 0.1), "urn:e2", "g2", "IfcWall", elements=("urn:e2", "urn:e3")),
        MapFeature("urn:b", "corner", Point(0.1, 0.7), "urn:e2", "g2", "IfcWall", glass=True),
    ]
    for x, y in ((0.4, 0.4), (5.0, -1.0)):  # the second answer reuses the rows made by the first
        fresh = results.feature_rows(feats, x, y)
        assert results.feature_rows_json(feats, x, y) == json.dumps(fresh, ensure_ascii=False, separators=(",", ":"))
    assert [r["feature"] for r in results.feature_rows(feats, 0.4, 0.4)] == ["urn:a", "urn:b", "urn:c"]  # b, c tie


def test_the_kept_near_rows_of_a_replaced_map_go_with_its_features() -> None:
    """The kept rows hold no feature: once a map's features are dropped (an index built again)
    they are collected and their rows go too (an id may then be reused by the next map's
    features, which must get rows of their own)."""
    import gc
    import json
    import weakref

    from shapely.geometry import Point

    from bimloc.query import results
    from bimloc.query.features import MapFeature

    def features(y: float) -> list[MapFeature]:
        return [MapFeature(f"urn:f{i}", "corner", Point(i, y), "urn:e", "g", "IfcWall") for i in range(50)]

    old = features(0.0)
    results.feature_rows_json(old, 0.0, 0.0)
    refs, ids = [weakref.ref(f) for f in old], {id(f) for f in old}
    assert ids <= results._ROW_JSON.keys()
    del old
    gc.collect()
    assert all(r() is None for r in refs)
    assert not ids & results._ROW_JSON.keys()
    new = features(1.0)
    assert results.feature_rows_json(new, 0.0, 0.0) == json.dumps(
        results.feature_rows(new, 0.0, 0.0), ensure_ascii=False, separators=(",", ":")
    )


def test_a_switch_moves_the_change_log_counter_in_its_own_update(store_dir, tmp_path) -> None:
    """What a robot polling an endpoint without push reads: each switch that flips something
    moves the counter by one and carries its number; a switch that flips nothing moves nothing."""
    import shutil

    from bimloc.query import changes, toggle

    shutil.copytree(store_dir, tmp_path / "s")
    st = EmbeddedStore(tmp_path / "s")
    try:
        storey = qmap.resolve_storey(st, "Level 0")
        f = next(x for x in qmap.storey_features(st, storey) if x.perceivable)
        start = changes.head(st.select(changes.HEAD))
        sel = toggle.Selection(iris=(f.iri,))
        t = toggle.switch(st, "disable", sel)
        assert changes.head(st.select(changes.HEAD)) == start + 1
        assert toggle.switch(st, "disable", sel).features == ()  # already off: flips nothing
        assert changes.head(st.select(changes.HEAD)) == start + 1
        toggle.undo(st, t.activity)
        assert changes.head(st.select(changes.HEAD)) == start + 2
        rows = st.select(
            f"SELECT ?act ?n WHERE {{ GRAPH <{ontology.TOGGLE_GRAPH}> {{ ?act <{ontology.CHANGE_NUMBER}> ?n }} }}",
            {"act": ox.NamedNode(t.activity)},
        )
        assert [int(r["n"].value) for r in rows] == [start + 1]
    finally:
        st.close()


def test_a_fuseki_batch_tells_a_skipped_one_from_an_applied_one(fuseki) -> None:
    """Fuseki answers a conditional update 204 whether it inserted or not: the batch record
    names the request that applied it. As on bimloc serve, a batch sent again is answered
    False, and a retry after a lost answer finds its first attempt's record (False, stored
    once)."""
    rs = RemoteStore(fuseki.url, retries=2)
    g = ox.NamedNode(ontology.run_graph("fuseki-once"))

    def one(text: str) -> list[ox.Quad]:
        return [ox.Quad(ox.NamedNode(f"urn:test:{text}"), LABEL, ox.Literal(text), g)]

    real, lost = rs.client.post, []

    def answer_lost(*args, **kw):
        r = real(*args, **kw)
        if not lost:  # the update went through; its answer did not come back
            lost.append(r)
            raise httpx.ReadTimeout("answer lost")
        return r

    try:
        assert rs.add_quads(one("once"), "fuseki-once.1") is True
        assert rs.add_quads(one("once"), "fuseki-once.1") is False
        rs.client.post = answer_lost  # type: ignore[method-assign]
        assert rs.add_quads(one("lost"), "fuseki-once.2") is False
        assert lost and rs.retried == 1
        rows = rs.select(f"SELECT ?l WHERE {{ GRAPH {g} {{ ?s ?p ?l }} }} ORDER BY ?l")
        assert [r["l"].value for r in rows] == ["lost", "once"]
    finally:
        rs.update(f"DROP SILENT GRAPH {g}")
        rs.close()


def test_the_kept_storey_map_answer_gives_the_current_generation(store_dir) -> None:
    """/api/map keeps its answer while the map does not move (association batches leave it),
    but the generation it names is the one it was asked at: a robot resumes the feed from
    there, not from when the answer was first made."""
    with served(store_dir, TOKEN) as url:
        rs = RemoteStore(url, update_token=TOKEN)
        storey = qmap.resolve_storey(rs, "Level 0")
        first = httpx.get(f"{_base(url)}/api/map", params={"storey": storey}).json()
        run = ox.NamedNode(ontology.run_graph("kept-map"))
        q = ox.Quad(ox.NamedNode("urn:test:a"), LABEL, ox.Literal("a"), run)
        r = httpx.post(
            f"{_base(url)}/api/batch",
            params={"id": "kept-map.1"},
            content=ox.serialize([q], format=ox.RdfFormat.N_QUADS),
            headers={**AUTH, "Content-Type": "application/n-quads"},
        )
        assert r.status_code == 200, r.text
        later = httpx.get(f"{_base(url)}/api/map", params={"storey": storey}).json()
        assert later["features"] == first["features"]
        assert later["generation"] == r.json()["generation"] > first["generation"]
        rs.close()
