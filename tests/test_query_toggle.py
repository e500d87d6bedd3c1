"""Feature toggling: round trips, the PROV record, undo, and that the robot's query sees it."""

from __future__ import annotations

from pathlib import Path

import pyoxigraph as ox
import pytest

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.query import map as query_map
from bimloc.query import toggle
from bimloc.query.store import EmbeddedStore

SAMPLE = Path(__file__).resolve().parents[1] / "examples" / "queries" / "sample-map.trig"
F = "https://w3id.org/bimloc/model/sample/feature/"


@pytest.fixture
def store() -> EmbeddedStore:
    s = EmbeddedStore()
    s.load(SAMPLE.read_bytes(), ox.RdfFormat.TRIG)
    return s


def near_ids(store: EmbeddedStore, x: float = 1, y: float = 1, r: float = 3) -> set[str]:
    return {f.iri.removeprefix(F) for f in query_map.near(store, "Level 0", x, y, r)}


def quads(store: EmbeddedStore) -> set[ox.Quad]:
    return {
        q
        for q in store.quads()
        if not (
            isinstance(q.graph_name, ox.NamedNode)
            and q.graph_name.value in (ontology.TOGGLE_GRAPH, ontology.CHANGE_GRAPH)  # the records
        )
    }


def test_disable_enable_round_trip_restores_every_triple(store: EmbeddedStore) -> None:
    before = quads(store)
    t = toggle.switch(store, "disable", toggle.Selection(ifc_class="IfcWall"), agent="alice")
    # IfcWall 10, 13 and 50 and the corners they join (c1 and c4 also join the IfcWallStandardCase)
    assert {i.removeprefix(F) for i in t.features} == {"w10", "w13", "w50", "c1", "c2", "c4"}
    assert near_ids(store) == {"w11"}
    back = toggle.switch(store, "enable", toggle.Selection(ifc_class="IfcWall"), agent="alice")
    assert set(back.features) == set(t.features)
    assert quads(store) == before
    assert near_ids(store) == {"w11", "w10", "c1"}


def test_disable_moves_perceivable_by_to_disabled_for_in_the_map_graph(store: EmbeddedStore) -> None:
    toggle.switch(store, "disable", toggle.Selection(iris=(F + "col20",)))
    g = ox.NamedNode(ontology.map_graph("sample"))
    f, lidar = ox.NamedNode(F + "col20"), ox.NamedNode(ontology.LIDAR2D)
    assert not list(store.quads(f, ox.NamedNode(ontology.PERCEIVABLE_BY), lidar, g))
    assert list(store.quads(f, ox.NamedNode(ontology.DISABLED_FOR), lidar, g))


def test_switch_is_recorded_with_prov(store: EmbeddedStore) -> None:
    t = toggle.switch(store, "disable", toggle.Selection(iris=(F + "col20", F + "w10")), agent="bob")
    rows = toggle.history(store)
    assert len(rows) == 1
    r = rows[0]
    assert r["act"].value == t.activity
    assert r["action"].value == "disable" and r["agentName"].value == "bob"
    assert r["sensor"].value == ontology.LIDAR2D and int(r["n"].value) == 2
    assert r["time"].datatype.value == ontology.XSD + "dateTime"
    ok = store.ask(
        ontology.sparql_prefixes()
        + "ASK { GRAPH ?g { ?act a prov:Activity ; prov:wasAssociatedWith ?a . ?a a prov:Agent } }",
    )
    assert ok is True


def test_only_changed_features_are_recorded_and_undo_reverses_exactly_those(store: EmbeddedStore) -> None:
    first = toggle.switch(store, "disable", toggle.Selection(iris=(F + "w10",)))
    second = toggle.switch(store, "disable", toggle.Selection(iris=(F + "w10", F + "w11")))
    assert second.features == (F + "w11",)  # w10 was already off
    u = toggle.undo(store)  # newest: the second switch
    assert u.features == (F + "w11",) and u.action == "enable"
    assert near_ids(store) == {"w11", "c1"}
    toggle.undo(store)  # now the first one
    assert near_ids(store) == {"w11", "w10", "c1"}
    with pytest.raises(BimlocError, match="no feature switch to undo"):
        toggle.undo(store)
    with pytest.raises(BimlocError, match="already undone"):
        toggle.undo(store, first.activity)


def test_glass_curtain_wall_is_not_enabled_by_enable(store: EmbeddedStore) -> None:
    """enable restores what was disabled; it does not override the perception rules."""
    t = toggle.switch(store, "enable", toggle.Selection(ifc_class="IfcCurtainWall"))
    assert t.features == ()
    state = {r["feature"].value: r["state"].value for r in toggle.list_features(store)}
    assert state[F + "w12"] == "not perceivable"


def test_where_pattern_selects_features(store: EmbeddedStore) -> None:
    t = toggle.switch(store, "disable", toggle.Selection(where="?feature a blc:ColumnFeature"))
    assert t.features == (F + "col20",)


def test_values_are_terms_not_text(store: EmbeddedStore) -> None:
    before = quads(store)
    evil = 'IfcWall" } ; DROP ALL ; INSERT DATA { <urn:x> <urn:y> "z'
    assert toggle.switch(store, "disable", toggle.Selection(ifc_class=evil)).features == ()
    with pytest.raises(BimlocError, match="not an IRI"):
        toggle.switch(store, "disable", toggle.Selection(iris=("http://a> } ; DROP ALL ; #",)))
    assert quads(store) == before
    assert toggle.history(store) == []


def test_where_with_service_is_refused(store: EmbeddedStore) -> None:
    with pytest.raises(BimlocError, match="SERVICE"):
        toggle.switch(
            store, "disable", toggle.Selection(where="SERVICE <http://127.0.0.1:9/> { ?feature ?p ?o }")
        )


def test_empty_selection_is_an_error(store: EmbeddedStore) -> None:
    with pytest.raises(BimlocError, match="say which features"):
        toggle.switch(store, "disable", toggle.Selection())


def test_agent_from_environment(monkeypatch: pytest.MonkeyPatch, store: EmbeddedStore) -> None:
    monkeypatch.setenv("BIMLOC_AGENT", "operator-7")
    toggle.switch(store, "disable", toggle.Selection(iris=(F + "w10",)))
    assert toggle.history(store)[0]["agentName"].value == "operator-7"


@pytest.mark.parametrize(
    "where",
    [
        "?feature ?p ?o } SERVICE <http://127.0.0.1:9/> { ?x ?y ?z",  # out of its braces
        "?feature ?p ?o . SERVICE <http://127.0.0.1:9/> { ?feature ?p ?o }",
        "?feature ?p ?o FILTER(",  # nothing the guard can parse: refused, not run
    ],
)
def test_where_is_guarded_on_the_query_it_becomes(store: EmbeddedStore, where: str) -> None:
    before = quads(store)
    with pytest.raises(BimlocError):
        toggle.switch(store, "disable", toggle.Selection(where=where))
    with pytest.raises(BimlocError):
        toggle.list_features(store, selection=toggle.Selection(where=where))
    assert quads(store) == before


def test_a_switch_carries_the_perceivable_set_without_a_scan(store: EmbeddedStore) -> None:
    # near() after a switch answers from its caches, and they hold what a fresh scan finds
    assert near_ids(store) == {"w11", "w10", "c1"}
    sets = [
        ("disable", ("w10", "c1")),
        ("enable", ("w10",)),
        ("disable", ("w11", "col20")),
        ("enable", ("c1", "w11")),
    ]
    for action, ids in sets:
        toggle.switch(store, action, toggle.Selection(iris=tuple(F + i for i in ids)))
        assert query_map.near_is_cached(store)
        fresh = {
            q.subject.value
            for q in store.quads(None, ox.NamedNode(ontology.PERCEIVABLE_BY), ox.NamedNode(ontology.LIDAR2D))
        }
        assert query_map.perceivable(store, "", "lidar2d") == fresh
    assert near_ids(store) == {"w11", "w10", "c1"}
    toggle.undo(store)  # the enable of c1 and w11, undone: a switch too
    assert query_map.near_is_cached(store)
    assert near_ids(store) == {"w10"}
