"""The comparison as RDF in its own named graph (``ontology.comparison_graph(id)``), PROV-linked
to the bag it was made from, and its catalog entry marked complete only after the data is in.
The proposal to disable ``perceivable_by`` for absent elements is recorded here; applying it
goes through :mod:`bimloc.query.toggle` (its own PROV record in the toggle graph)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pyoxigraph as ox

from bimloc import ontology as O
from bimloc.mapping.compare import Comparison
from bimloc.query.map import storey_crs
from bimloc.query.store import GraphStore


def _d(v: float) -> ox.Literal:
    return ox.Literal(repr(float(v)), datatype=ox.NamedNode(O.XSD + "double"))


def now() -> ox.Literal:
    return ox.Literal(dt.datetime.now(dt.timezone.utc).isoformat(), datatype=ox.NamedNode(O.XSD + "dateTime"))


def comparison_quads(
    cmp: Comparison,
    comparison_id: str,
    bag: str | Path,
    storey_iri: str,
    crs: str | None,
    started: ox.Literal,
) -> list[ox.Quad]:
    g = ox.NamedNode(O.comparison_graph(comparison_id))
    act = ox.NamedNode(f"{O.BASE}compare/{O.slug(comparison_id)}")
    a = ox.NamedNode(O.RDF + "type")
    N = ox.NamedNode
    q: list[ox.Quad] = []

    def add(s: ox.NamedNode, p: str, o) -> None:
        q.append(ox.Quad(s, N(p), o, g))

    bag_iri = N(Path(bag).resolve().as_uri())
    for t in (O.COMPARISON, O.PROV + "Activity"):
        add(act, O.RDF + "type", N(t))
    add(act, O.PROV + "used", bag_iri)
    add(act, O.PROV + "used", N(storey_iri))
    add(act, O.PROV + "startedAtTime", started)
    q.append(ox.Quad(bag_iri, a, N(O.PROV + "Entity"), g))
    for e in cmp.elements:
        dev = N(f"{act.value}/deviation/{O.slug(e.global_id)}")
        add(dev, O.RDF + "type", N(O.ELEMENT_DEVIATION))
        add(dev, O.RDF + "type", N(O.PROV + "Entity"))
        add(dev, O.PROV + "wasGeneratedBy", act)
        add(dev, O.DEVIATION_OF, N(e.element))
        add(dev, O.GLOBAL_ID, ox.Literal(e.global_id))
        add(dev, O.STATUS, N(O.STATUSES[e.status]))
        add(dev, O.COVERAGE, _d(e.coverage))
        for iri, _ in e.features:
            add(dev, O.ABOUT_FEATURE, N(iri))
        if e.status == "displaced":
            add(dev, O.OFFSET_X, _d(e.offset[0]))
            add(dev, O.OFFSET_Y, _d(e.offset[1]))
            add(dev, O.OFFSET, _d((e.offset[0] ** 2 + e.offset[1] ** 2) ** 0.5))
            add(dev, O.ANGLE, _d(e.angle))
        if e.status == "absent":
            for iri, _ in e.features:
                add(act, O.PROPOSED_DISABLE, N(iri))
    for k, geom in enumerate(cmp.unmodelled):
        dev = N(f"{act.value}/unmodelled/{k}")
        geo = N(f"{dev.value}/geom")
        for t in (O.ELEMENT_DEVIATION, O.PROV + "Entity", O.GEO + "Feature"):
            add(dev, O.RDF + "type", N(t))
        add(dev, O.PROV + "wasGeneratedBy", act)
        add(dev, O.STATUS, N(O.UNMODELLED))
        add(dev, O.HAS_GEOMETRY, geo)
        add(geo, O.RDF + "type", N(O.GEO + "Geometry"))
        text = O.wkt(crs, geom.wkt) if crs else geom.wkt
        add(geo, O.AS_WKT, ox.Literal(text, datatype=N(O.WKT_LITERAL)))
    return q


def write_comparison(
    store: GraphStore,
    cmp: Comparison,
    comparison_id: str,
    bag: str | Path,
    storey_iri: str,
    started: ox.Literal,
) -> str:
    """Data first, then the catalog entry with ``blc:complete true``: a crash in between leaves
    a comparison that readers see as incomplete, never a half one marked complete."""
    crs = storey_crs(store, storey_iri)
    graph = O.comparison_graph(comparison_id)
    store.update(f"DROP SILENT GRAPH <{graph}>")
    store.add_quads(comparison_quads(cmp, comparison_id, bag, storey_iri, crs, started))
    act = ox.NamedNode(f"{O.BASE}compare/{O.slug(comparison_id)}")
    cat = ox.NamedNode(O.CATALOG_GRAPH)
    N = ox.NamedNode
    store.add_quads(
        [
            ox.Quad(act, N(O.RDF + "type"), N(O.COMPARISON), cat),
            ox.Quad(act, N(O.GRAPH), N(graph), cat),
            ox.Quad(act, N(O.PROV + "endedAtTime"), now(), cat),
            ox.Quad(act, N(O.COMPLETE), ox.Literal(True), cat),
        ]
    )
    return act.value


def apply_disable(
    store: GraphStore, cmp: Comparison, agent: str | None = None
) -> tuple[str, tuple[str, ...]]:
    """Switch off ``perceivable_by`` for the features of absent elements (undoable toggle)."""
    from bimloc.query.toggle import Selection, switch

    iris = tuple(sorted({iri for e in cmp.elements if e.status == "absent" for iri, _ in e.features}))
    if not iris:
        return "", ()
    t = switch(store, "disable", Selection(iris=iris), agent=agent)
    return t.activity, t.features
