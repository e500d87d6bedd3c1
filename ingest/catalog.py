"""The catalog entry that makes an ingested model visible, and the listing of what is stored.

The entry (``<model> a blc:Model ; blc:complete true ...`` in ``CATALOG_GRAPH``) is the commit
marker that :meth:`bimloc.query.store.GraphStore.commit` writes after the model's graphs (see
:mod:`bimloc.query.commit`), so a model is listed exactly when its graphs are complete.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import pyoxigraph as ox

from bimloc import ontology
from bimloc.query.store import GraphStore

MODEL = ontology.BLC + "Model"
COMPLETE = ontology.BLC + "complete"
GRAPH = ontology.BLC + "graph"
SOURCE_FILE = ontology.BLC + "sourceFile"
SCHEMA = ontology.BLC + "ifcSchema"
TRIPLES = ontology.BLC + "tripleCount"
GENERATED = ontology.PROV + "generatedAtTime"


def model_iri(model_id: str) -> str:
    """The catalog subject of a model id (slugged, so any file stem makes a valid IRI)."""
    return f"{ontology.BASE}model/{ontology.slug(model_id)}"


def entry(
    model_id: str, source: Path, schema: str, graphs: dict[str, int], when: datetime | None = None
) -> bytes:
    """N-Triples of one model's catalog entry; ``graphs`` maps graph IRI -> triple count."""
    m = ox.NamedNode(model_iri(model_id))
    when = when or datetime.now(timezone.utc)
    triples = [
        ox.Triple(m, ox.NamedNode(ontology.RDF + "type"), ox.NamedNode(MODEL)),
        ox.Triple(m, ox.NamedNode(ontology.RDFS + "label"), ox.Literal(model_id)),
        ox.Triple(
            m, ox.NamedNode(COMPLETE), ox.Literal("true", datatype=ox.NamedNode(ontology.XSD + "boolean"))
        ),
        ox.Triple(
            m,
            ox.NamedNode(GENERATED),
            ox.Literal(when.isoformat(timespec="seconds"), datatype=ox.NamedNode(ontology.XSD + "dateTime")),
        ),
        ox.Triple(m, ox.NamedNode(SOURCE_FILE), ox.Literal(str(source.resolve()))),
        ox.Triple(m, ox.NamedNode(SCHEMA), ox.Literal(schema)),
    ]
    total = 0
    for g, n in graphs.items():
        triples.append(ox.Triple(m, ox.NamedNode(GRAPH), ox.NamedNode(g)))
        total += n
    triples.append(
        ox.Triple(
            m, ox.NamedNode(TRIPLES), ox.Literal(str(total), datatype=ox.NamedNode(ontology.XSD + "integer"))
        )
    )
    return ox.serialize(triples, format=ox.RdfFormat.N_TRIPLES)


@dataclass(frozen=True)
class ModelRecord:
    """One committed model as the catalog lists it: its IRI and label, the IFC file it came from,
    its schema, when it was generated (ISO 8601), its triple count and its graphs."""

    iri: str
    label: str
    source: str
    schema: str
    generated: str
    triples: int
    graphs: tuple[str, ...]


_LIST = (
    ontology.sparql_prefixes()
    + f"""SELECT ?m ?label ?src ?schema ?t ?n (GROUP_CONCAT(STR(?g); separator=" ") AS ?graphs) WHERE {{
  GRAPH <{ontology.CATALOG_GRAPH}> {{
    ?m a blc:Model ; blc:complete true ; blc:graph ?g .
    OPTIONAL {{ ?m rdfs:label ?label }} OPTIONAL {{ ?m blc:sourceFile ?src }}
    OPTIONAL {{ ?m blc:ifcSchema ?schema }} OPTIONAL {{ ?m prov:generatedAtTime ?t }}
    OPTIONAL {{ ?m blc:tripleCount ?n }}
  }} }} GROUP BY ?m ?label ?src ?schema ?t ?n ORDER BY ?label"""
)


def list_models(store: GraphStore) -> list[ModelRecord]:
    rows = store.select(_LIST)

    def val(r: dict, k: str) -> str:
        return r[k].value if k in r else ""

    return [
        ModelRecord(
            val(r, "m"),
            val(r, "label"),
            val(r, "src"),
            val(r, "schema"),
            val(r, "t"),
            int(val(r, "n") or 0),
            tuple(sorted(val(r, "graphs").split())),
        )
        for r in rows
    ]
