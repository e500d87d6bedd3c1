"""The catalog entry that makes an ingested model visible, and the listing of what is stored.

The entry (``<model> a blc:Model ; blc:complete true ...`` in ``CATALOG_GRAPH``) is the commit
marker: a first ingest records its graphs as ``blc:pendingGraph``, bulk-loads them and writes
the entry last (``EmbeddedStore.recover`` drops pending graphs after a crash); a re-ingest is one
SPARQL update of the difference. So a model is listed exactly when its graphs are complete.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import pyoxigraph as ox

from bimloc import ontology as O
from bimloc.query.store import PENDING_GRAPH, GraphStore

MODEL = O.BLC + "Model"
COMPLETE = O.BLC + "complete"
GRAPH = O.BLC + "graph"
SOURCE_FILE = O.BLC + "sourceFile"
SCHEMA = O.BLC + "ifcSchema"
TRIPLES = O.BLC + "tripleCount"
GENERATED = O.PROV + "generatedAtTime"


def model_iri(model_id: str) -> str:
    return f"{O.BASE}model/{O.slug(model_id)}"


def entry(
    model_id: str, source: Path, schema: str, graphs: dict[str, int], when: datetime | None = None
) -> bytes:
    """N-Triples of one model's catalog entry; ``graphs`` maps graph IRI -> triple count."""
    m = ox.NamedNode(model_iri(model_id))
    when = when or datetime.now(timezone.utc)
    triples = [
        ox.Triple(m, ox.NamedNode(O.RDF + "type"), ox.NamedNode(MODEL)),
        ox.Triple(m, ox.NamedNode(O.RDFS + "label"), ox.Literal(model_id)),
        ox.Triple(m, ox.NamedNode(COMPLETE), ox.Literal("true", datatype=ox.NamedNode(O.XSD + "boolean"))),
        ox.Triple(
            m,
            ox.NamedNode(GENERATED),
            ox.Literal(when.isoformat(timespec="seconds"), datatype=ox.NamedNode(O.XSD + "dateTime")),
        ),
        ox.Triple(m, ox.NamedNode(SOURCE_FILE), ox.Literal(str(source.resolve()))),
        ox.Triple(m, ox.NamedNode(SCHEMA), ox.Literal(schema)),
    ]
    total = 0
    for g, n in graphs.items():
        triples.append(ox.Triple(m, ox.NamedNode(GRAPH), ox.NamedNode(g)))
        total += n
    triples.append(
        ox.Triple(m, ox.NamedNode(TRIPLES), ox.Literal(str(total), datatype=ox.NamedNode(O.XSD + "integer")))
    )
    return ox.serialize(triples, format=ox.RdfFormat.N_TRIPLES)


@dataclass(frozen=True)
class ModelRecord:
    iri: str
    label: str
    source: str
    schema: str
    generated: str
    triples: int
    graphs: tuple[str, ...]


_LIST = (
    O.sparql_prefixes()
    + f"""SELECT ?m ?label ?src ?schema ?t ?n (GROUP_CONCAT(STR(?g); separator=" ") AS ?graphs) WHERE {{
  GRAPH <{O.CATALOG_GRAPH}> {{
    ?m a blc:Model ; blc:complete true ; blc:graph ?g .
    OPTIONAL {{ ?m rdfs:label ?label }} OPTIONAL {{ ?m blc:sourceFile ?src }}
    OPTIONAL {{ ?m blc:ifcSchema ?schema }} OPTIONAL {{ ?m prov:generatedAtTime ?t }}
    OPTIONAL {{ ?m blc:tripleCount ?n }}
  }} }} GROUP BY ?m ?label ?src ?schema ?t ?n ORDER BY ?label"""
)


def list_models(store: GraphStore) -> list[ModelRecord]:
    rows = store.query(_LIST)
    assert isinstance(rows, list)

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


def _quads(data: bytes, graph: str) -> set[ox.Quad]:
    g = ox.NamedNode(graph)
    return {
        ox.Quad(t.subject, t.predicate, t.object, g) for t in ox.parse(data, format=ox.RdfFormat.N_TRIPLES)
    }


def _lines(nt: bytes) -> set[bytes]:
    """N-Triples as a set of lines in pyoxigraph's own spelling (so both sides compare)."""
    canon = ox.serialize(ox.parse(nt, format=ox.RdfFormat.N_TRIPLES), format=ox.RdfFormat.N_TRIPLES)
    return set(canon.splitlines())


def _stored_lines(st: ox.Store, graph: str) -> set[bytes]:
    # The store keeps some literals by value ("2."^^xsd:double comes back as "2"): such lines
    # differ from the new ones and are deleted and re-inserted, which stores the same value.
    data = st.dump(format=ox.RdfFormat.N_TRIPLES, from_graph=ox.NamedNode(graph)) or b""
    return set(data.splitlines())


def _triples_nt(quads: set[ox.Quad]) -> bytes:
    return ox.serialize([q.triple for q in quads], format=ox.RdfFormat.N_TRIPLES) or b""


def _update_text(remove: dict[str, set[bytes]], add: dict[str, set[bytes]]) -> str:
    """One SPARQL update applying a line-level difference (N-Triples lines are valid SPARQL
    triples); empty when nothing changed."""

    def block(op: str, parts: dict[str, set[bytes]]) -> str | None:
        body = " ".join(
            f"GRAPH <{g}> {{ {b' '.join(lines).decode('utf-8')} }}" for g, lines in parts.items() if lines
        )
        return f"{op} {{ {body} }}" if body else None

    return " ;\n".join(b for b in (block("DELETE DATA", remove), block("INSERT DATA", add)) if b)


def commit_model(store: GraphStore, model_id: str, graphs: dict[str, bytes], catalog_entry: bytes) -> str:
    """Make ``graphs`` the model's content and its catalog entry current, atomically.

    Measured on FZK-Haus (325k triples): a transactional ``load`` takes 13 s, staging + MOVE
    65 s, one big INSERT DATA update 34 s, ``bulk_load`` 2.9 s but it is not atomic. So:

    - first ingest (the model's graphs are empty and it has no catalog entry): ``bulk_load``
      the graphs, then write the catalog entry (the commit marker) in its own transaction. A
      model without an entry is not listed; if the load fails its partial graphs are removed.
    - re-ingest: the difference between the stored and the new triples (compared as lines in
      pyoxigraph's own N-Triples spelling) is applied in ONE SPARQL update (DELETE DATA +
      INSERT DATA), so readers see the old model or the new one, never a mix; re-ingesting an
      unchanged file rewrites only the catalog timestamp. A change of the whole model costs
      as much as that big update (about 34 s for FZK-Haus); blank nodes force a DROP + INSERT.

    Returns which path was taken ("bulk" or "diff")."""
    st: ox.Store | None = getattr(store, "store", None)
    m = ox.NamedNode(model_iri(model_id))
    cat = ox.NamedNode(O.CATALOG_GRAPH)
    if st is None:  # a remote store: its own replace_graphs is atomic per graph set
        store.replace_graphs(graphs)
        store.update(f"DELETE WHERE {{ GRAPH <{O.CATALOG_GRAPH}> {{ ?m ?p ?o }} }}", {"m": m})
        store.update(_update_text({}, {O.CATALOG_GRAPH: _lines(catalog_entry)}))
        return "remote"
    old_entry = set(st.quads_for_pattern(m, None, None, cat))
    existing = any(next(iter(st.quads_for_pattern(None, None, None, ox.NamedNode(g))), None) for g in graphs)
    new_entry = _quads(catalog_entry, O.CATALOG_GRAPH)
    if not old_entry and not existing:
        # named first, so that a store reopened after a crash mid-load drops them (store.recover)
        pending = [ox.Quad(m, PENDING_GRAPH, ox.NamedNode(g), cat) for g in graphs]
        st.extend(pending)
        try:
            for g, data in graphs.items():
                st.bulk_load(data, format=ox.RdfFormat.N_TRIPLES, to_graph=ox.NamedNode(g))
            st.extend(new_entry)
        except BaseException:
            for g in graphs:
                st.remove_graph(ox.NamedNode(g))
            raise
        finally:
            for q in pending:
                st.remove(q)
        st.flush()
        _bump(store)
        return "bulk"
    remove: dict[str, set[bytes]] = {}
    add: dict[str, set[bytes]] = {}
    drop: list[str] = []
    for g, data in graphs.items():
        new, old = _lines(data), _stored_lines(st, g)
        remove[g], add[g] = old - new, new - old
        if any(line.startswith(b"_:") or b" _:" in line for line in remove[g]):
            drop.append(g)  # DELETE DATA cannot name blank nodes: rewrite this graph whole
            remove[g], add[g] = set(), new
    old_cat, new_cat = _lines(_triples_nt(old_entry)), _lines(_triples_nt(new_entry))
    remove[O.CATALOG_GRAPH], add[O.CATALOG_GRAPH] = old_cat - new_cat, new_cat - old_cat
    ops = [f"DROP SILENT GRAPH <{g}>" for g in drop]
    ops += [t for t in (_update_text(remove, add),) if t]
    text = " ;\n".join(ops)
    if text:
        st.update(text)
        st.flush()
    _bump(store)
    return "diff"


def _bump(store: GraphStore) -> None:
    if hasattr(store, "generation"):
        store.generation += 1  # caches (spatial index) key on it
