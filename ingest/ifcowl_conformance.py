"""Is our ifcOWL graph the same graph IFCtoRDF writes? (the conformance check)

Both sides name instances ``base + Class_stepid`` (their bases differ) and name generated nodes
(value nodes, list cells) with counters that depend on traversal order, so a plain triple diff
is useless. We map instances to ``urn:step:Class_id`` and give every generated node a canonical
label from its content: a value node by (class, literal), a list cell by the path from the
instance that owns the list (subject, property, position). If the labelling is injective on both
sides and the relabelled triple sets are equal, that labelling *is* a graph isomorphism (a
witness, no search needed, so it scales to the 325k-triple models). Small graphs are also checked
with ``rdflib.compare.isomorphic`` treating generated nodes as blank nodes.

Known divergences (IFCtoRDF is wrong, we do not copy it) are applied to a copy of *their* graph,
or of *ours*, only in the ``normalised`` comparison, never in the converter:

- STEP string escapes (``\\X2\\00FC\\X0\\``): IFCtoRDF writes them raw; we write the decoded text.
- IFCtoRDF deletes every ``'`` and ``=`` from string values (its ``filterExtras``) and drops
  trailing white space.
- IFCtoRDF shares one value node per (value property, literal) across the whole file, whatever
  the attribute's type, so a coordinate ``2100.`` can come out typed ``IfcPositiveLengthMeasure``
  because some other attribute used 2100 first. We share per (class, literal); the normalised
  comparison merges value nodes by literal and ignores their class.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field

import pyoxigraph as ox

from bimloc.ontology import EXPRESS, LIST, RDF

Triple = tuple[str, str, str]
TYPE = RDF + "type"
_ID_RE = re.compile(r"^(.*)_(\d+)$")
_HAS = {
    EXPRESS + p for p in ("hasString", "hasDouble", "hasInteger", "hasBoolean", "hasLogical", "hasHexBinary")
}


def decode_step_string(s: str) -> str:
    """Decode ISO 10303-21 string escapes (\\X2\\, \\X4\\, \\X\\, \\S\\, \\\\)."""
    if "\\" not in s:
        return s
    out: list[str] = []
    i = 0
    while i < len(s):
        if s.startswith("\\X2\\", i) or s.startswith("\\X4\\", i):
            width = 4 if s[i + 2] == "2" else 8
            end = s.find("\\X0\\", i + 4)
            if end < 0:
                out.append(s[i:])
                break
            hexs = s[i + 4 : end]
            if width == 4:
                out.append(bytes.fromhex(hexs).decode("utf-16-be", "replace"))
            else:
                out.extend(chr(int(hexs[k : k + 8], 16)) for k in range(0, len(hexs), 8))
            i = end + 4
        elif s.startswith("\\X\\", i) and i + 5 <= len(s):
            out.append(bytes.fromhex(s[i + 3 : i + 5]).decode("latin-1"))
            i += 5
        elif s.startswith("\\S\\", i) and i + 4 <= len(s):
            out.append(chr(ord(s[i + 3]) + 128))
            i += 4
        elif s.startswith("\\\\", i):
            out.append("\\")
            i += 2
        else:
            out.append(s[i])
            i += 1
    return "".join(out)


def ifctordf_string(s: str) -> str:
    """What IFCtoRDF makes of a (decoded) string value: ``'`` and ``=`` removed, trailing
    white space dropped."""
    return s.replace("'", "").replace("=", "").rstrip()


def _term(t: ox.NamedNode | ox.Literal | ox.BlankNode) -> str:
    if isinstance(t, ox.Literal):
        return f"L{t.datatype.value}|{t.value}"
    if isinstance(t, ox.BlankNode):
        return f"_:{t.value}"
    return t.value


def parse(data: bytes, fmt: ox.RdfFormat) -> list[Triple]:
    return [(_term(t.subject), t.predicate.value, _term(t.object)) for t in ox.parse(data, format=fmt)]


@dataclass
class Canonical:
    """A graph with instances relabelled by STEP id and generated nodes by content, so two
    converters' outputs compare as sets."""

    triples: set[Triple]
    unlabelled: int  # generated nodes that got no label (should be 0)
    collisions: int  # labels given to two different nodes (should be 0)


def canonicalise(
    triples: Iterable[Triple], base: str, step_ids: set[int], string_map=None, merge_values: bool = False
) -> Canonical:
    """Relabel instances by STEP id and generated nodes by content (see module docstring)."""
    triples = list(triples)

    def kind(term: str) -> str | None:
        if term == base:
            return "urn:model"
        if term.startswith(base):
            m = _ID_RE.match(term[len(base) :])
            if m and int(m.group(2)) in step_ids:
                return f"urn:step:{m.group(1)}_{m.group(2)}"
            return None  # generated
        return term

    fixed: dict[str, str] = {}
    generated: set[str] = set()
    for s, _p, o in triples:
        for t in (s, o):
            if t in fixed or t in generated or t.startswith("L"):
                continue
            k = kind(t)
            if k is None:
                generated.add(t)
            else:
                fixed[t] = k
    out_edges: dict[str, list[tuple[str, str]]] = defaultdict(list)
    types: dict[str, str] = {}
    for s, p, o in triples:
        if p == TYPE and s in generated:
            types[s] = o
        out_edges[s].append((p, o))
    label: dict[str, str] = {}
    # value nodes: (class, property, literal)
    for n in generated:
        for p, o in out_edges.get(n, ()):
            if p in _HAS:
                if string_map is not None and p == EXPRESS + "hasString":
                    dt, _, lex = o[1:].partition("|")
                    o = f"L{dt}|{string_map(lex)}"
                label[n] = f"val|{p}|{o}" if merge_values else f"val|{types.get(n)}|{p}|{o}"
    # list cells: from each anchored (or already labelled) node along its edges, breadth first
    frontier = [n for n in out_edges if n not in generated or n in label]
    while frontier:
        nxt = []
        for n in frontier:
            owner = label.get(n) or fixed.get(n, n)
            for p, o in out_edges.get(n, ()):
                if o in generated and o not in label and p != TYPE:
                    if p == LIST + "hasNext":
                        label[o] = owner + ">"
                    else:
                        label[o] = f"{owner}|{p}"
                    nxt.append(o)
        frontier = nxt
    unlabelled = len(generated - label.keys())
    collisions = 0 if merge_values else len(label) - len(set(label.values()))
    values = {n for n, lab in label.items() if lab.startswith("val|")}

    def rl(t: str) -> str:
        if t in label:
            return "gen:" + label[t]
        if string_map is not None and t.startswith(f"L{XSD_STRING}|"):
            return f"L{XSD_STRING}|{string_map(t[len(XSD_STRING) + 2 :])}"
        return fixed.get(t, t)

    keep = (t for t in triples if not (merge_values and t[1] == TYPE and t[0] in values))
    return Canonical({(rl(s), p, rl(o)) for s, p, o in keep}, unlabelled, collisions)


XSD_STRING = "http://www.w3.org/2001/XMLSchema#string"


@dataclass
class Comparison:
    """Our ifcOWL against IFCtoRDF's for one file: the triple counts, whether the graphs are
    isomorphic as written and once IFCtoRDF's documented string bugs are applied, and a sample
    of the differences."""

    name: str
    ours: int
    theirs: int
    strict: bool  # isomorphic as written
    normalised: bool  # isomorphic once the documented IFCtoRDF bugs are applied to our strings
    only_ours: list[Triple] = field(default_factory=list)
    only_theirs: list[Triple] = field(default_factory=list)
    note: str = ""


def compare(
    name: str,
    ours: bytes,
    our_base: str,
    theirs: bytes,
    their_base: str,
    step_ids: set[int],
    sample: int = 5,
    strict: bool = True,
) -> Comparison:
    """``strict=False`` skips the as-written comparison (half the time on large models)."""
    a = parse(ours, ox.RdfFormat.N_TRIPLES)
    b = parse(theirs, ox.RdfFormat.TURTLE)
    note = ""
    is_strict = False
    if strict:
        ca, cb = canonicalise(a, our_base, step_ids), canonicalise(b, their_base, step_ids)
        is_strict = _equal(ca, cb)
        if ca.unlabelled or cb.unlabelled or ca.collisions or cb.collisions:
            note = f"labelling incomplete (ours {ca.unlabelled}/{ca.collisions}, theirs {cb.unlabelled}/{cb.collisions})"
    na = canonicalise(a, our_base, step_ids, string_map=ifctordf_string, merge_values=True)
    nb = canonicalise(
        b,
        their_base,
        step_ids,
        string_map=lambda s: ifctordf_string(decode_step_string(s)),
        merge_values=True,
    )
    normalised = _equal(na, nb)
    if na.unlabelled or nb.unlabelled:
        note = f"unlabelled generated nodes: ours {na.unlabelled}, theirs {nb.unlabelled}"
    return Comparison(
        name,
        len(set(a)),
        len(set(b)),
        is_strict,
        normalised,
        sorted(na.triples - nb.triples)[:sample],
        sorted(nb.triples - na.triples)[:sample],
        note,
    )


def _equal(a: Canonical, b: Canonical) -> bool:
    return not (a.unlabelled or b.unlabelled or a.collisions or b.collisions) and a.triples == b.triples


def rdflib_isomorphic(ours: bytes, our_base: str, theirs: bytes, their_base: str, step_ids: set[int]) -> bool:
    """Independent check for small graphs: rdflib isomorphism with generated nodes as bnodes."""
    import rdflib
    from rdflib.compare import isomorphic

    def graph(triples: list[Triple], base: str) -> rdflib.Graph:
        g = rdflib.Graph()

        def term(t: str):
            if t.startswith("L"):
                dt, _, lex = t[1:].partition("|")
                return rdflib.Literal(lex, datatype=rdflib.URIRef(dt))
            if t == base:
                return rdflib.URIRef("urn:model")
            if t.startswith(base):
                m = _ID_RE.match(t[len(base) :])
                if m and int(m.group(2)) in step_ids:
                    return rdflib.URIRef(f"urn:step:{m.group(1)}_{m.group(2)}")
                return rdflib.BNode(t[len(base) :])
            return rdflib.URIRef(t)

        for s, p, o in triples:
            g.add((term(s), rdflib.URIRef(p), term(o)))
        return g

    return isomorphic(
        graph(parse(ours, ox.RdfFormat.N_TRIPLES), our_base),
        graph(parse(theirs, ox.RdfFormat.TURTLE), their_base),
    )
