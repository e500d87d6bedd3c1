"""Write batches that are applied whole or not at all, and at most once.

A client names each batch (``batch_id``). The store records ``<batch/ID> a blc:WriteBatch`` in
``BATCH_GRAPH`` in the same transaction that adds the batch's quads, and skips a batch whose
record is already there. So a client that timed out and sends the batch again cannot store
it twice, even when the batch holds blank nodes or values that differ between attempts
(set semantics alone would hide only exact repeats).

- embedded store: one ``Store.extend`` (a transaction), the check and the write under the
  store's write lock;
- ``bimloc serve``: ``POST /api/batch?id=ID`` with the quads as (gzip) N-Quads; the server
  does the embedded write;
- any other SPARQL 1.1 endpoint (Fuseki): ONE update, ``INSERT { quads + record } WHERE {
  FILTER NOT EXISTS { record } }``, which the endpoint runs as one transaction.
"""

from __future__ import annotations

import re
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from datetime import datetime, timezone

import pyoxigraph as ox

from bimloc import ontology
from bimloc.core.errors import BimlocError

BATCH_GRAPH = ox.NamedNode(ontology.BATCH_GRAPH)
WRITE_BATCH = ox.NamedNode(ontology.WRITE_BATCH)
RDF_TYPE = ox.NamedNode(ontology.RDF + "type")
_ID = re.compile(r"[A-Za-z0-9._~:-]{1,128}")


def new_id() -> str:
    """A fresh batch id (random: two clients never pick the same one)."""
    return uuid.uuid4().hex


def batch_node(batch_id: str) -> ox.NamedNode:
    """The IRI recording ``batch_id``; ids are 1-128 characters of ``[A-Za-z0-9._~:-]``."""
    if not isinstance(batch_id, str) or not _ID.fullmatch(batch_id):
        raise BimlocError(f"batch id must be 1-128 characters of A-Z a-z 0-9 . _ ~ : -, got {batch_id!r}")
    return ox.NamedNode(ontology.batch_iri(batch_id))


def record(batch_id: str, count: int | None) -> list[ox.Quad]:
    """The quads that say the batch was applied (written with it); ``count`` is the quads it
    added, when known (a graph replaced or dropped has none to state)."""
    b = batch_node(batch_id)
    xsd = ontology.XSD
    now = datetime.now(timezone.utc).isoformat()
    out = [
        ox.Quad(b, RDF_TYPE, WRITE_BATCH, BATCH_GRAPH),
        ox.Quad(
            b,
            ox.NamedNode(ontology.PROV + "generatedAtTime"),
            ox.Literal(now, datatype=ox.NamedNode(xsd + "dateTime")),
            BATCH_GRAPH,
        ),
    ]
    if count is not None:
        integer = ox.NamedNode(xsd + "integer")
        out.append(
            ox.Quad(
                b, ox.NamedNode(ontology.QUAD_COUNT), ox.Literal(str(count), datatype=integer), BATCH_GRAPH
            )
        )
    return out


def record_update(batch_id: str) -> str:
    """The ``INSERT DATA`` operation recording ``batch_id``, to end an update request with."""
    triples = " ".join(f"{q.triple} ." for q in record(batch_id, None))
    return f"INSERT DATA {{ GRAPH {BATCH_GRAPH} {{ {triples} }} }}"


def conditional_update(quads: Sequence[ox.Quad], batch_id: str, call: str | None = None) -> str:
    """The ONE SPARQL update adding ``quads`` and the batch record unless the record exists.
    ``call`` (a random token of this request) goes into the record, so the client can ask
    whether it was this request that applied the batch (:func:`applied_by`). Terms are
    written by pyoxigraph (escaped N-Triples tokens), never from user text."""
    b = batch_node(batch_id)
    groups: dict[str, list[str]] = {}
    mine = [ox.Quad(b, ox.NamedNode(ontology.WRITTEN_BY_CALL), ox.Literal(call), BATCH_GRAPH)] if call else []
    for q in [*quads, *record(batch_id, len(quads)), *mine]:
        g = "" if isinstance(q.graph_name, ox.DefaultGraph) else str(q.graph_name)
        groups.setdefault(g, []).append(f"{q.triple} .")
    body = "\n".join(
        (f"GRAPH {g} {{ " + "\n".join(ts) + " }") if g else "\n".join(ts) for g, ts in groups.items()
    )
    return f"INSERT {{ {body} }}\nWHERE {{ FILTER NOT EXISTS {{ GRAPH {BATCH_GRAPH} {{ {b} a {WRITE_BATCH} }} }} }}"


def applied_by(batch_id: str, call: str) -> str:
    """The ASK whether the batch's record carries ``call``: the conditional update sent with
    that token applied it, rather than finding it already there."""
    node = batch_node(batch_id)
    return f"ASK {{ GRAPH {BATCH_GRAPH} {{ {node} {ox.NamedNode(ontology.WRITTEN_BY_CALL)} {ox.Literal(call)} }} }}"


# What the map caches read (query/index.py, query/map.py): these predicates make any quad part
# of the map; the attribute ones only on an element a feature represents or on a storey; rdf:type
# only with a map class as its object.
_STRUCTURE = {
    ox.NamedNode(p)
    for p in (
        ontology.GEO + "asWKT",
        ontology.GEO + "asGML",
        ontology.GEO + "hasDefaultGeometry",
        ontology.HAS_GEOMETRY,
        ontology.IN_STOREY,
        ontology.REPRESENTS,
        ontology.PERCEIVABLE_BY,
        ontology.STOREY_CRS,
    )
}
_ATTRIBUTES = {
    ox.NamedNode(p)
    for p in (ontology.GLOBAL_ID, ontology.IFC_CLASS, ontology.IS_GLASS, ontology.RDFS + "label")
}
_MAP_CLASSES = {ox.NamedNode(c) for c in (*ontology.FEATURE_KINDS.values(), ontology.BOT + "Storey")}


def touches_map(quads: Sequence[ox.Quad], lookup: Callable[..., Iterator[ox.Quad]]) -> bool:
    """Whether adding ``quads`` may change what the map caches read: the map index, the
    geometry index, the storeys, the perceivable sets. Only a batch wholly in run graphs and
    the batch records, using no map predicate, leaves them (a localizer's associations).
    ``lookup`` is the store's ``quads(s, p, o, g)`` scan: an attribute such as ``globalId``
    belongs to the map when its subject is an element some feature represents, or a storey."""
    run_prefix = ontology.run_graph("x")[:-1]
    for q in quads:
        g = q.graph_name
        if not isinstance(g, ox.NamedNode) or not (g == BATCH_GRAPH or g.value.startswith(run_prefix)):
            return True
    represents, storey = ox.NamedNode(ontology.REPRESENTS), ox.NamedNode(ontology.BOT + "Storey")
    checked: set[ox.NamedNode | ox.BlankNode | ox.Triple] = set()
    for q in quads:
        p = q.predicate
        if p in _STRUCTURE or (p == RDF_TYPE and q.object in _MAP_CLASSES):
            return True
        if p in _ATTRIBUTES and q.subject not in checked:
            checked.add(q.subject)
            for pattern in ((None, represents, q.subject), (q.subject, RDF_TYPE, storey)):
                if next(iter(lookup(*pattern)), None) is not None:
                    return True
    return False


def map_graphs(quads: Iterable[ox.Quad]) -> list[str]:
    """The named graphs a batch writes that robots care about: anything but runs, the
    catalog and the batch records (a localizer's associations are not a map change)."""
    skip = (ontology.CATALOG_GRAPH, ontology.BATCH_GRAPH)
    run_prefix = ontology.run_graph("x")[:-1]
    out = set()
    for q in quads:
        g = q.graph_name
        name = g.value if isinstance(g, ox.NamedNode) else ""
        if name in skip or name.startswith(run_prefix):
            continue
        out.add(name)
    return sorted(out)
