"""The index path must never change results: rewritten queries vs plain FILTER scans on random
geometries and random query shapes; index refresh on store updates."""

from __future__ import annotations

import random

import pyoxigraph as ox
import pytest
import shapely

from bimloc.ontology import GEO, GEOF, UOM, XSD
from bimloc.query.geosparql import GeoSparqlStore
from bimloc.query.index import geometry_index
from bimloc.query.rewrite import plan, rewrite
from bimloc.query.store import EmbeddedStore

CRS = "https://w3id.org/bimloc/crs/rand/storey/1"
OTHER = "https://w3id.org/bimloc/crs/rand/storey/2"
P = f"PREFIX geo: <{GEO}> PREFIX geof: <{GEOF}> PREFIX uom: <{UOM}> PREFIX ex: <urn:ex:>\n"
WKT = ox.NamedNode(GEO + "wktLiteral")


def wkt(g: shapely.Geometry, crs: str = CRS) -> ox.Literal:
    return ox.Literal(f"<{crs}> {g.wkt}", datatype=WKT)


def random_geometry(rng: random.Random) -> shapely.Geometry:
    x, y = rng.uniform(0, 100), rng.uniform(0, 100)
    k = rng.random()
    if k < 0.3:
        return shapely.Point(x, y)
    if k < 0.6:
        return shapely.LineString([(x, y), (x + rng.uniform(-8, 8), y + rng.uniform(-8, 8))])
    return shapely.box(x, y, x + rng.uniform(0.5, 10), y + rng.uniform(0.5, 10))


def make_stores(seed: int, n: int = 300) -> tuple[GeoSparqlStore, GeoSparqlStore]:
    """The same random data twice: with the index rewrite, and with plain functions only."""
    rng = random.Random(seed)
    quads = []
    for i in range(n):
        f, g = ox.NamedNode(f"urn:ex:f{i}"), ox.NamedNode(f"urn:ex:g{i}")
        crs = OTHER if rng.random() < 0.1 else CRS
        quads += [
            ox.Quad(f, ox.NamedNode(GEO + "hasGeometry"), g),
            ox.Quad(f, ox.NamedNode(GEO + "hasDefaultGeometry"), g),
            ox.Quad(g, ox.NamedNode(GEO + "asWKT"), wkt(random_geometry(rng), crs)),
            ox.Quad(
                f, ox.NamedNode("urn:ex:rank"), ox.Literal(str(i % 7), datatype=ox.NamedNode(XSD + "integer"))
            ),
        ]
    indexed, plain = EmbeddedStore(None), EmbeddedStore(None)
    for s in (indexed, plain):
        s.add_quads(quads)
    return GeoSparqlStore(indexed), GeoSparqlStore(plain, rewrite=False)


def canon(rows: list[dict]) -> list[tuple]:
    return sorted(tuple(sorted((k, str(v)) for k, v in r.items())) for r in rows)


def random_query(rng: random.Random) -> tuple[str, dict]:
    c = random_geometry(rng)
    const = f'"<{CRS}> {c.wkt}"^^geo:wktLiteral'
    rel = rng.choice(
        ["sfIntersects", "sfWithin", "sfContains", "sfTouches", "sfOverlaps", "ehInside", "rcc8po"]
    )
    r = round(rng.uniform(0, 15), 2)
    shapes = [
        (f"FILTER(geof:distance(?w, {const}, uom:metre) < {r})", {}),
        (f"FILTER({r} >= geof:distance({const}, ?w, uom:metre))", {}),
        (f"FILTER(geof:{rel}(?w, {const}))", {}),
        (f"FILTER(geof:{rel}({const}, ?w))", {}),
        (f"FILTER(geof:{rel}(?w, ?c) && ?rank > 2)", {"c": wkt(c)}),
        (
            "FILTER(geof:distance(?w, ?c, uom:metre) <= ?r)",
            {"c": wkt(c), "r": ox.Literal(str(r), datatype=ox.NamedNode(XSD + "double"))},
        ),
        (f"FILTER(geof:distance(?w, {const}, uom:kilometre) < {r / 1000})", {}),
    ]
    filt, b = rng.choice(shapes)
    body = f"?f geo:hasGeometry ?g . ?g geo:asWKT ?w . ?f ex:rank ?rank . {filt}"
    proj = " ".join(["?f", "?rank", *(f"?{k}" for k in b)])
    return P + f"SELECT {proj} WHERE {{ {body} }}", b


@pytest.mark.parametrize("seed", range(4))
def test_index_path_equals_brute_force_on_random_queries(seed: int) -> None:
    indexed, plain = make_stores(seed)
    rng = random.Random(1000 + seed)
    rewritten = 0
    for _ in range(25):
        q, b = random_query(rng)
        assert plan(q), q  # every shape above is one the index answers
        rewritten += "VALUES ?w" in rewrite(indexed, q, b)
        assert canon(indexed.select(q, b)) == canon(plain.select(q, b)), q
    assert rewritten == 25


def test_queries_the_index_must_not_rewrite() -> None:
    indexed, plain = make_stores(7, n=80)
    c = f'"<{CRS}> POINT (50 50)"^^geo:wktLiteral'
    for body in [
        # only bound inside an OPTIONAL: a VALUES join would bind it where the data does not
        f"?f ex:rank ?rank OPTIONAL {{ ?f geo:hasGeometry/geo:asWKT ?w }} FILTER(geof:sfIntersects(?w, {c}) || ?rank = 1)",
        f"?f geo:hasGeometry/geo:asWKT ?w FILTER(!geof:sfDisjoint(?w, {c}))",
        f"?f geo:hasGeometry/geo:asWKT ?w FILTER(geof:distance(?w, {c}, uom:metre) > 30)",
        f"{{ SELECT ?f WHERE {{ ?f geo:hasGeometry/geo:asWKT ?w FILTER(geof:sfIntersects(?w, {c})) }} }} ?f ex:rank ?rank",
    ]:
        q = P + f"SELECT * WHERE {{ {body} }}"
        assert "VALUES ?w" not in rewrite(indexed, q), body
        assert canon(indexed.select(q)) == canon(plain.select(q)), body


def test_topology_property_rewrite_equals_filter_formulation() -> None:
    indexed, plain = make_stores(3, n=120)
    for rel in ["sfIntersects", "sfWithin", "sfContains", "sfTouches", "sfDisjoint"]:
        q = P + f"SELECT ?o WHERE {{ ex:f5 geo:{rel} ?o . ?o geo:hasGeometry ?x }}"
        brute = P + (
            "SELECT ?o WHERE { ex:f5 geo:hasDefaultGeometry/geo:asWKT ?a . ?o geo:hasGeometry ?x . "
            f"?o geo:hasDefaultGeometry/geo:asWKT ?b FILTER(geof:{rel}(?a, ?b)) }}"
        )
        assert canon(indexed.select(q)) == canon(plain.select(brute)), rel
        assert plain.select(q) == []  # without the rewrite only asserted triples count


def test_index_refreshes_when_the_store_changes() -> None:
    s, _ = make_stores(1, n=20)
    before = geometry_index(s)
    assert geometry_index(s) is before  # cached per generation
    p = shapely.Point(500, 500)
    s.add_quads([ox.Quad(ox.NamedNode("urn:ex:gnew"), ox.NamedNode(GEO + "asWKT"), wkt(p))])
    after = geometry_index(s)
    assert after is not before and len(after.literals) == len(before.literals) + 1
    q = (
        P
        + f'SELECT ?g WHERE {{ ?g geo:asWKT ?w FILTER(geof:distance(?w, "<{CRS}> POINT (500 501)"^^geo:wktLiteral, uom:metre) < 2) }}'
    )
    assert [r["g"].value for r in s.select(q)] == ["urn:ex:gnew"]
    s.update("DELETE WHERE { <urn:ex:gnew> ?p ?o }")
    assert s.select(q) == []
