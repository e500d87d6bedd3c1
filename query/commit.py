"""The commit marker protocol of an embedded store: how a model's graphs become visible at once.

A catalogued subject (a model) is listed exactly when its ``CATALOG_GRAPH`` entry (with
``blc:complete true``) is there, and the entry is written only once its graphs are complete:

- first commit (the graphs are empty and the subject has no entry): the graphs are named as
  ``blc:pendingGraph`` of the subject, ``bulk_load``-ed (fast, but not atomic), then the entry is
  written in its own transaction. :func:`recover`, run by every read-write open, drops the
  pending graphs of a subject that never got its entry, so a crash leaves it whole or absent;
- later commits: the difference between the stored and the new triples (compared as lines in
  pyoxigraph's own N-Triples spelling) is ONE SPARQL update (DELETE DATA + INSERT DATA), so
  readers see the old graphs or the new ones, never a mix. Blank nodes cannot be named by DELETE
  DATA, so a graph holding them is dropped and inserted whole in that same update.
"""

from __future__ import annotations

from collections.abc import Mapping

import pyoxigraph as ox

from bimloc import ontology

PENDING_GRAPH = ox.NamedNode(ontology.PENDING_GRAPH)
CATALOG = ox.NamedNode(ontology.CATALOG_GRAPH)
COMPLETE = ox.NamedNode(ontology.COMPLETE)
STAGING = "urn:bimloc:staging:"


def recover(st: ox.Store) -> None:
    """Undo what a writer killed mid-commit left: staging graphs (of ``replace_graphs``, never
    visible as data) and the pending graphs of subjects that never got their entry."""
    for g in list(st.named_graphs()):
        if isinstance(g, ox.NamedNode) and g.value.startswith(STAGING):
            st.remove_graph(g)
    for q in list(st.quads_for_pattern(None, PENDING_GRAPH, None, CATALOG)):
        if next(iter(st.quads_for_pattern(q.subject, COMPLETE, None, CATALOG)), None) is None:
            st.remove_graph(q.object)
        st.remove(q)


def _quads(data: bytes, graph: str) -> set[ox.Quad]:
    g = ox.NamedNode(graph)
    return {
        ox.Quad(t.subject, t.predicate, t.object, g) for t in ox.parse(data, format=ox.RdfFormat.N_TRIPLES)
    }


def lines(nt: bytes) -> set[bytes]:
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


def update_text(remove: dict[str, set[bytes]], add: dict[str, set[bytes]]) -> str:
    """One SPARQL update applying a line-level difference (N-Triples lines are valid SPARQL
    triples); empty when nothing changed."""

    def block(op: str, parts: dict[str, set[bytes]]) -> str | None:
        body = " ".join(f"GRAPH <{g}> {{ {b' '.join(ls).decode('utf-8')} }}" for g, ls in parts.items() if ls)
        return f"{op} {{ {body} }}" if body else None

    return " ;\n".join(b for b in (block("DELETE DATA", remove), block("INSERT DATA", add)) if b)


def _first(st: ox.Store, subject: ox.NamedNode, graphs: Mapping[str, bytes], entry: set[ox.Quad]) -> None:
    # named first, so that a store reopened after a crash mid-load drops them (recover)
    pending = [ox.Quad(subject, PENDING_GRAPH, ox.NamedNode(g), CATALOG) for g in graphs]
    st.extend(pending)
    try:
        for g, data in graphs.items():
            st.bulk_load(data, format=ox.RdfFormat.N_TRIPLES, to_graph=ox.NamedNode(g))
        st.extend(entry)
    except BaseException:
        for g in graphs:
            st.remove_graph(ox.NamedNode(g))
        raise
    finally:
        for q in pending:
            st.remove(q)
    st.flush()


def _difference(
    st: ox.Store, graphs: Mapping[str, bytes], old_entry: set[ox.Quad], entry: set[ox.Quad]
) -> None:
    remove: dict[str, set[bytes]] = {}
    add: dict[str, set[bytes]] = {}
    drop: list[str] = []
    for g, data in graphs.items():
        new, old = lines(data), _stored_lines(st, g)
        remove[g], add[g] = old - new, new - old
        if any(line.startswith(b"_:") or b" _:" in line for line in remove[g]):
            drop.append(g)  # DELETE DATA cannot name blank nodes: rewrite this graph whole
            remove[g], add[g] = set(), new
    old_cat, new_cat = lines(_triples_nt(old_entry)), lines(_triples_nt(entry))
    remove[ontology.CATALOG_GRAPH], add[ontology.CATALOG_GRAPH] = old_cat - new_cat, new_cat - old_cat
    ops = [f"DROP SILENT GRAPH <{g}>" for g in drop]
    ops += [t for t in (update_text(remove, add),) if t]
    text = " ;\n".join(ops)
    if text:
        st.update(text)
        st.flush()


def commit_embedded(st: ox.Store, subject: str, graphs: Mapping[str, bytes], entry: bytes) -> str:
    """:meth:`bimloc.query.store.GraphStore.commit` on a pyoxigraph store this process owns."""
    m = ox.NamedNode(subject)
    old_entry = set(st.quads_for_pattern(m, None, None, CATALOG))
    existing = any(next(iter(st.quads_for_pattern(None, None, None, ox.NamedNode(g))), None) for g in graphs)
    new_entry = _quads(entry, ontology.CATALOG_GRAPH)
    if not old_entry and not existing:
        _first(st, m, graphs, new_entry)
        return "bulk"
    _difference(st, graphs, old_entry, new_entry)
    return "diff"
