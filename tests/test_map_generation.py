"""The map caches key on writes that may change the map, not on every write: a fleet writing
its association batches keeps the indexes, and every write that touches the map (a feature,
a geometry, an element's attribute, a switch) still invalidates them (issue 17)."""

from __future__ import annotations

import pyoxigraph as ox
import pytest
from conftest import copy_example

from bimloc import ontology
from bimloc.query import map as qmap
from bimloc.query import toggle
from bimloc.query.index import geometry_index, map_index
from bimloc.query.open import open_store

RUN = ontology.run_graph("mapgen")


@pytest.fixture
def store(example_store_dir, tmp_path_factory):
    s = open_store(copy_example(example_store_dir, tmp_path_factory))
    yield s
    s.close()


def _wall(store):
    storey = qmap.resolve_storey(store, "Level 0")
    f = next(x for x in qmap.storey_features(store, storey) if x.perceivable and x.kind == "wall_face")
    return storey, f


def _association(f, seq: int, graph: str = RUN) -> list[ox.Quad]:
    """An association in the shape the localizer writes (it names the element's globalId)."""
    a, g = ox.NamedNode(f"{ontology.BASE}run/mapgen/assoc/{seq}"), ox.NamedNode(graph)
    return [
        ox.Quad(a, ox.NamedNode(ontology.RDF + "type"), ox.NamedNode(ontology.ASSOCIATION), g),
        ox.Quad(a, ox.NamedNode(ontology.OF_FEATURE), ox.NamedNode(f.iri), g),
        ox.Quad(a, ox.NamedNode(ontology.OF_ELEMENT), ox.NamedNode(f.element), g),
        ox.Quad(a, ox.NamedNode(ontology.GLOBAL_ID), ox.Literal(f.global_id), g),
    ]


def _near(store, storey, f) -> set[str]:
    c = f.geometry.centroid
    return {x.iri for x in qmap.near(store, storey, c.x, c.y, 1.0)}


def test_an_association_batch_keeps_the_map_caches(store) -> None:
    storey, f = _wall(store)
    assert f.iri in _near(store, storey, f)
    geo, idx, gen = geometry_index(store), map_index(store), store.map_generation
    for i in range(3):
        assert store.add_quads(_association(f, i), f"mapgen.{i}")
    assert store.generation > gen  # the store moved on ...
    assert store.map_generation == gen and store.index_generation == gen  # ... its map did not
    assert geometry_index(store) is geo and map_index(store) is idx
    assert f.iri in _near(store, storey, f)


@pytest.mark.parametrize(
    "write",
    [
        "map graph",  # a batch into the map graph, even of an attribute nobody reads
        "geometry in a run graph",  # a run graph that carries a geometry literal
        "element attribute in a run graph",  # an ifcClass on an element a feature represents
        "switch",  # a feature switched off (a SPARQL update on the toggle graph)
    ],
)
def test_a_write_to_the_map_invalidates_the_caches(store, write: str) -> None:
    storey, f = _wall(store)
    assert f.iri in _near(store, storey, f)
    geo, gen, index_gen = geometry_index(store), store.map_generation, store.index_generation
    map_graph = next(
        q.graph_name.value for q in store.quads(ox.NamedNode(f.iri), ox.NamedNode(ontology.IN_STOREY))
    )
    el = ox.NamedNode(f.element)
    if write == "map graph":
        store.add_quads(
            [ox.Quad(el, ox.NamedNode("urn:test:note"), ox.Literal("x"), ox.NamedNode(map_graph))]
        )
    elif write == "geometry in a run graph":
        wkt = ox.Literal("POINT (1 2)", datatype=ox.NamedNode(ontology.GEO + "wktLiteral"))
        g = ox.NamedNode("urn:test:g")
        store.add_quads([ox.Quad(g, ox.NamedNode(ontology.GEO + "asWKT"), wkt, ox.NamedNode(RUN))])
    elif write == "element attribute in a run graph":
        cls = ox.Literal("IfcWallStandardCase")
        store.add_quads([ox.Quad(el, ox.NamedNode(ontology.IFC_CLASS), cls, ox.NamedNode(RUN))])
    else:
        toggle.switch(store, "disable", toggle.Selection(iris=(f.iri,)))
    assert store.map_generation > gen
    if write == "geometry in a run graph":
        assert len(geometry_index(store).literals) == len(geo.literals) + 1
    if write == "switch":  # the perceivable set moves, the spatial indexes stay
        assert f.iri not in _near(store, storey, f)
        assert geometry_index(store) is geo and store.index_generation == index_gen
    else:
        assert store.index_generation > index_gen
