"""The robot's query on a hand-made map graph written per ARCHITECTURE.md's schema."""

from __future__ import annotations

import math

import pyoxigraph as ox
import pytest

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.query.map import near, resolve_storey, storey_features
from bimloc.query.store import EmbeddedStore

M = ontology.model_base("unit")
STOREY, CRS = M + "IfcBuildingStorey_1", ontology.storey_crs("unit", 1)
LIDAR = ox.NamedNode(ontology.LIDAR2D)


def _n(iri: str) -> ox.NamedNode:
    return ox.NamedNode(iri)


def feature(
    kind: str, name: str, element: str, wkt: str, on: bool = True, cls: str = "IfcWall"
) -> list[ox.Quad]:
    """One ObjectFeatureRepresentation with its element and geometry, in the map graph."""
    g = _n(ontology.map_graph("unit"))
    f, geom, el = _n(M + f"feature/{name}"), _n(M + f"feature/{name}/geom"), _n(M + element)
    a = _n(ontology.RDF + "type")
    t = [
        (el, a, _n(ontology.BOT + "Element")),
        (el, _n(ontology.GLOBAL_ID), ox.Literal(f"gid-{element}")),
        (el, _n(ontology.IFC_CLASS), ox.Literal(cls)),
        (el, _n(ontology.IS_GLASS), ox.Literal("false", datatype=_n(ontology.XSD + "boolean"))),
        (el, _n(ontology.REPRESENTED_BY), f),
        (f, a, _n(ontology.OBJECT_FEATURE_REPRESENTATION)),
        (f, a, _n(ontology.FEATURE_KINDS[kind])),
        (f, a, _n(ontology.GEO + "Feature")),
        (f, _n(ontology.REPRESENTS), el),
        (f, _n(ontology.IN_STOREY), _n(STOREY)),
        (f, _n(ontology.HAS_GEOMETRY), geom),
        (f, _n(ontology.GEO + "hasDefaultGeometry"), geom),
        (geom, a, _n(ontology.GEO + "Geometry")),
        (geom, _n(ontology.AS_WKT), ox.Literal(ontology.wkt(CRS, wkt), datatype=_n(ontology.WKT_LITERAL))),
    ]
    t.append((f, _n(ontology.PERCEIVABLE_BY if on else ontology.DISABLED_FOR), LIDAR))
    return [ox.Quad(s, p, o, g) for s, p, o in t]


@pytest.fixture
def store() -> EmbeddedStore:
    s = EmbeddedStore(None)
    g = _n(ontology.map_graph("unit"))
    a = _n(ontology.RDF + "type")
    quads = [
        ox.Quad(_n(STOREY), a, _n(ontology.BOT + "Storey"), g),
        ox.Quad(_n(STOREY), _n(ontology.RDFS + "label"), ox.Literal("Level 1"), g),
        ox.Quad(_n(STOREY), _n(ontology.STOREY_CRS), _n(CRS), g),
    ]
    quads += feature("wall_face", "w1", "IfcWall_10", "LINESTRING (0 0, 5 0)")
    quads += feature("wall_face", "w2", "IfcWall_11", "LINESTRING (0 10, 5 10)")
    quads += feature("corner", "c1", "IfcWall_10", "POINT (5 0)")
    quads += feature("column", "col", "IfcColumn_12", "POLYGON ((2 2, 3 2, 3 3, 2 3, 2 2))", cls="IfcColumn")
    quads += feature(
        "wall_face", "glass", "IfcCurtainWall_13", "LINESTRING (1 1, 4 1)", on=False, cls="IfcCurtainWall"
    )
    s.add_quads(quads)
    return s


def names(fs) -> list[str]:
    return [f.iri.rsplit("/", 1)[-1] for f in fs]


def test_near_returns_perceivable_features_within_radius(store: EmbeddedStore) -> None:
    got = near(store, "Level 1", 0.0, -1.0, radius=6.0)
    assert names(got) == ["c1", "col", "w1"]  # w2 is 11 m away; glass is switched off
    col = next(f for f in got if f.kind == "column")
    assert col.element == M + "IfcColumn_12" and col.global_id == "gid-IfcColumn_12"
    assert col.ifc_class == "IfcColumn" and math.isclose(col.geometry.area, 1.0)


def test_radius_is_inclusive_and_exact(store: EmbeddedStore) -> None:
    assert names(near(store, "Level 1", 2.5, 5.0, radius=5.0)) == ["col", "w1", "w2"]
    assert names(near(store, "Level 1", 2.5, 5.0, radius=2.0)) == ["col"]
    assert names(near(store, "Level 1", 2.5, 5.0, radius=1.99)) == []


def test_disabled_feature_never_returned_and_toggle_is_immediate(store: EmbeddedStore) -> None:
    assert "glass" not in names(near(store, "Level 1", 2.5, 1.0, radius=0.5))
    f = f"<{M}feature/glass>"
    store.update(
        f"DELETE DATA {{ GRAPH <{ontology.map_graph('unit')}> {{ {f} <{ontology.DISABLED_FOR}> <{ontology.LIDAR2D}> }} }};"
        f"INSERT DATA {{ GRAPH <{ontology.map_graph('unit')}> {{ {f} <{ontology.PERCEIVABLE_BY}> <{ontology.LIDAR2D}> }} }}"
    )
    assert "glass" in names(near(store, "Level 1", 2.5, 1.0, radius=0.5))
    store.update(f"DELETE WHERE {{ GRAPH ?g {{ {f} <{ontology.PERCEIVABLE_BY}> ?s }} }}")
    assert "glass" not in names(near(store, "Level 1", 2.5, 1.0, radius=0.5))


def test_store_update_refreshes_index(store: EmbeddedStore) -> None:
    assert names(near(store, "Level 1", 20.0, 20.0, radius=1.0)) == []
    store.add_quads(feature("corner", "c9", "IfcWall_19", "POINT (20 20.5)"))
    assert names(near(store, "Level 1", 20.0, 20.0, radius=1.0)) == ["c9"]


def test_storey_features_flags_perceivable(store: EmbeddedStore) -> None:
    fs = {f.iri.rsplit("/", 1)[-1]: f for f in storey_features(store, "Level 1")}
    assert set(fs) == {"w1", "w2", "c1", "col", "glass"}
    assert not fs["glass"].perceivable and fs["w1"].perceivable


def test_storey_by_iri_and_unknown_storey(store: EmbeddedStore) -> None:
    assert resolve_storey(store, STOREY) == STOREY
    assert names(near(store, STOREY, 0, 0, 0.1)) == ["w1"]
    with pytest.raises(BimlocError, match="no storey 'Roof'"):
        near(store, "Roof", 0, 0)
    with pytest.raises(BimlocError, match="radius"):
        near(store, "Level 1", 0, 0, radius=float("nan"))


class NoGeneration:
    """A store seen as a remote endpoint is: SELECTs only, no write counter."""

    generation = map_generation = index_generation = None

    def __init__(self, inner: EmbeddedStore) -> None:
        self.inner, self.location = inner, "http://example.invalid/sparql"

    def select(self, sparql, bindings=None):  # type: ignore[no-untyped-def]
        return self.inner.select(sparql, bindings)


def test_near_without_generation_uses_catalog_stamp(store: EmbeddedStore) -> None:
    remote = NoGeneration(store)
    assert names(near(remote, "Level 1", 0.0, -1.0)) == names(near(store, "Level 1", 0.0, -1.0))
    f = f"<{M}feature/w1>"
    store.update(f"DELETE WHERE {{ GRAPH ?g {{ {f} <{ontology.PERCEIVABLE_BY}> ?s }} }}")
    assert "w1" not in names(near(remote, "Level 1", 0.0, -1.0))  # switches: immediate
    # a new model commit (catalog marker) makes the client-side index rebuild
    store.add_quads(feature("corner", "c7", "IfcWall_17", "POINT (0 -1)"))
    assert "c7" not in names(near(remote, "Level 1", 0.0, -1.0))  # no commit marker yet
    cat = _n(ontology.CATALOG_GRAPH)
    store.add_quads(
        [
            ox.Quad(
                _n(M),
                _n(ontology.BLC + "complete"),
                ox.Literal("true", datatype=_n(ontology.XSD + "boolean")),
                cat,
            ),
            ox.Quad(_n(M), _n(ontology.PROV + "generatedAtTime"), ox.Literal("2026-12-12T10:00:00Z"), cat),
        ]
    )
    assert "c7" in names(near(remote, "Level 1", 0.0, -1.0))
    assert "c7" in names(storey_features(remote, "Level 1"))


def test_fast_rows_equal_the_sparql_join(store: EmbeddedStore) -> None:
    from bimloc.query.index import MAP_FEATURES, scanned_rows

    fast = scanned_rows(store)
    slow = [{k: v.value for k, v in r.items()} for r in store.select(MAP_FEATURES)]

    def key(r: dict) -> tuple:
        return tuple(sorted(r.items()))

    assert sorted(map(key, fast)) == sorted(map(key, slow)) and len(fast) == 5


def test_switch_keeps_the_map_index_geometry_change_rebuilds_it(store: EmbeddedStore) -> None:
    from bimloc.query.index import map_index

    near(store, "Level 1", 0, 0)
    before = map_index(store)
    store.update(f"DELETE WHERE {{ GRAPH ?g {{ <{M}feature/w1> <{ontology.PERCEIVABLE_BY}> ?s }} }}")
    assert map_index(store) is before  # a switch: same geometry, index kept
    assert "w1" not in names(near(store, "Level 1", 0, 0))
    g = ontology.map_graph("unit")
    store.update(
        f"DELETE WHERE {{ GRAPH <{g}> {{ <{M}feature/w2/geom> <{ontology.AS_WKT}> ?w }} }};"
        f'INSERT DATA {{ GRAPH <{g}> {{ <{M}feature/w2/geom> <{ontology.AS_WKT}> "<{CRS}> LINESTRING (0 0.5, 5 0.5)"^^<{ontology.WKT_LITERAL}> }} }}'
    )
    assert map_index(store) is not before
    assert "w2" in names(near(store, "Level 1", 0, 0, radius=1.0))
