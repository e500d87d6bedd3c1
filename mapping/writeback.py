"""The comparison as RDF in its own named graph (``ontology.comparison_graph(id)``), PROV-linked
to the bag it was made from, and its catalog entry marked complete only after the data is in.
The proposal to disable ``perceivable_by`` for absent elements is recorded here; applying it
goes through :mod:`bimloc.query.toggle` (its own PROV record in the toggle graph)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pyoxigraph as ox

from bimloc import ontology
from bimloc.mapping.compare import Comparison
from bimloc.query.map import storey_crs
from bimloc.query.store import GraphStore


def _d(v: float) -> ox.Literal:
    return ox.Literal(repr(float(v)), datatype=ox.NamedNode(ontology.XSD + "double"))


def now() -> ox.Literal:
    return ox.Literal(
        dt.datetime.now(dt.timezone.utc).isoformat(), datatype=ox.NamedNode(ontology.XSD + "dateTime")
    )


def comparison_quads(
    cmp: Comparison,
    comparison_id: str,
    bag: str | Path,
    storey_iri: str,
    crs: str | None,
    started: ox.Literal,
) -> list[ox.Quad]:
    """The quads of one comparison's named graph: the PROV activity and each element's verdict."""
    g = ox.NamedNode(ontology.comparison_graph(comparison_id))
    act = ox.NamedNode(f"{ontology.BASE}compare/{ontology.slug(comparison_id)}")
    a = ox.NamedNode(ontology.RDF + "type")
    node = ox.NamedNode
    q: list[ox.Quad] = []

    def add(s: ox.NamedNode, p: str, o) -> None:
        q.append(ox.Quad(s, node(p), o, g))

    bag_iri = node(Path(bag).resolve().as_uri())
    for t in (ontology.COMPARISON, ontology.PROV + "Activity"):
        add(act, ontology.RDF + "type", node(t))
    add(act, ontology.PROV + "used", bag_iri)
    add(act, ontology.PROV + "used", node(storey_iri))
    add(act, ontology.PROV + "startedAtTime", started)
    q.append(ox.Quad(bag_iri, a, node(ontology.PROV + "Entity"), g))
    for e in cmp.elements:
        dev = node(f"{act.value}/deviation/{ontology.slug(e.global_id)}")
        add(dev, ontology.RDF + "type", node(ontology.ELEMENT_DEVIATION))
        add(dev, ontology.RDF + "type", node(ontology.PROV + "Entity"))
        add(dev, ontology.PROV + "wasGeneratedBy", act)
        add(dev, ontology.DEVIATION_OF, node(e.element))
        add(dev, ontology.GLOBAL_ID, ox.Literal(e.global_id))
        add(dev, ontology.STATUS, node(ontology.STATUSES[e.status]))
        add(dev, ontology.COVERAGE, _d(e.coverage))
        for iri, _ in e.features:
            add(dev, ontology.ABOUT_FEATURE, node(iri))
        if e.status == "displaced":
            add(dev, ontology.OFFSET_X, _d(e.offset[0]))
            add(dev, ontology.OFFSET_Y, _d(e.offset[1]))
            add(dev, ontology.OFFSET, _d((e.offset[0] ** 2 + e.offset[1] ** 2) ** 0.5))
            add(dev, ontology.ANGLE, _d(e.angle))
        if e.status == "absent":
            for iri, _ in e.features:
                add(act, ontology.PROPOSED_DISABLE, node(iri))
    for k, geom in enumerate(cmp.unmodelled):
        dev = node(f"{act.value}/unmodelled/{k}")
        geo = node(f"{dev.value}/geom")
        for t in (ontology.ELEMENT_DEVIATION, ontology.PROV + "Entity", ontology.GEO + "Feature"):
            add(dev, ontology.RDF + "type", node(t))
        add(dev, ontology.PROV + "wasGeneratedBy", act)
        add(dev, ontology.STATUS, node(ontology.UNMODELLED))
        add(dev, ontology.HAS_GEOMETRY, geo)
        add(geo, ontology.RDF + "type", node(ontology.GEO + "Geometry"))
        text = ontology.wkt(crs, geom.wkt) if crs else geom.wkt
        add(geo, ontology.AS_WKT, ox.Literal(text, datatype=node(ontology.WKT_LITERAL)))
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
    graph = ontology.comparison_graph(comparison_id)
    store.update(f"DROP SILENT GRAPH <{graph}>")
    store.add_quads(comparison_quads(cmp, comparison_id, bag, storey_iri, crs, started))
    act = ox.NamedNode(f"{ontology.BASE}compare/{ontology.slug(comparison_id)}")
    cat = ox.NamedNode(ontology.CATALOG_GRAPH)
    node = ox.NamedNode
    store.add_quads(
        [
            ox.Quad(act, node(ontology.RDF + "type"), node(ontology.COMPARISON), cat),
            ox.Quad(act, node(ontology.GRAPH), node(graph), cat),
            ox.Quad(act, node(ontology.PROV + "endedAtTime"), now(), cat),
            ox.Quad(act, node(ontology.COMPLETE), ox.Literal(True), cat),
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
