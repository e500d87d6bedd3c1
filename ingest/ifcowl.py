"""IFC -> ifcOWL N-Triples, following IFCtoRDF's conventions (see ``bimloc.ingest.express``).

Speed: N-Triples text is written directly. Each entity type's attribute plan is compiled once
into small emitter functions; instance IRIs are formatted once per entity; value nodes are
shared per (class, lexical value) as IFCtoRDF does, so each distinct value is formatted once.
No rdflib in this path.

Node IRIs: instances are ``base + Class_stepid``; generated nodes (value nodes and list cells)
are ``base + Class_n`` numbered from the file's largest STEP id + 1, like IFCtoRDF (which numbers
them in Java hash-map order, so the numbers differ; conformance treats them as blank nodes).

Lexical form of REAL values: ifcopenshell parses reals to doubles, but IFCtoRDF keeps the
file's text (``0.`` , ``1.00000000000E-5``). When the source path is known the file's own
spellings are recovered by one scan of its DATA section; otherwise STEP style is used.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING

from bimloc.ingest.express import (
    PRIMITIVES,
    Chain,
    EntityRef,
    Enum,
    Repeated,
    Select,
    Shape,
    Simple,
    entity_plan,
    ifcowl_namespace,
    shape_of_declaration,
)
from bimloc.ontology import EXPRESS, LIST, OWL, RDF, XSD

if TYPE_CHECKING:
    import ifcopenshell

TYPE = f"<{RDF}type>"
HAS_CONTENTS = f"<{LIST}hasContents>"
HAS_NEXT = f"<{LIST}hasNext>"
_LOGICAL = {True: f"<{EXPRESS}TRUE>", False: f"<{EXPRESS}FALSE>"}
_UNKNOWN = f"<{EXPRESS}UNKNOWN>"
_NEG_ZERO = "-0"  # key for -0.0, which compares (and hashes) equal to 0.0
_STRING_RE = re.compile(rb"'(?:[^']|'')*'")
_REAL_RE = re.compile(rb"(?<![\w#.])[-+]?\d+\.\d*(?:[Ee][-+]?\d+)?")
_CHUNK = 1 << 16  # lines per write when streaming

Emit = Callable[[str, str, object], None]
Term = Callable[[object], str | None]


def real_lexicals(path: str | Path) -> dict[object, str]:
    """Map each REAL value of the file to its spelling there (the most frequent, if several)."""
    data = Path(path).read_bytes()
    data = _STRING_RE.sub(b"''", data[max(data.find(b"DATA;"), 0) :])  # digits in text are not reals
    best: dict[object, tuple[int, str]] = {}
    for tok, count in Counter(_REAL_RE.findall(data)).items():
        lex = tok.decode("ascii")
        v = float(lex)
        key = _NEG_ZERO if v == 0.0 and math.copysign(1.0, v) < 0 else v
        if count > best.get(key, (0, ""))[0]:
            best[key] = (count, lex)
    return {k: lex for k, (_, lex) in best.items()}


def step_real(v: float) -> str:
    """STEP-style spelling of a double (``12.``, ``0.5``), used when the file text is unknown."""
    if v.is_integer() and abs(v) < 1e15:
        return ("-0." if math.copysign(1.0, v) < 0 else "0.") if v == 0 else f"{int(v)}."
    return repr(v)


def _escape(s: str) -> str:
    if "\\" in s or '"' in s or "\n" in s or "\r" in s:
        s = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\r", "\\r")
    return s


def _bits_to_hex(bits: str) -> str:
    if bits and len(bits) % 4 == 0 and set(bits) <= {"0", "1"}:
        return f"{int(bits, 2):0{len(bits) // 4}X}"
    return bits


def _memo(table: dict, key: Shape, make: Callable):
    """Compile once per shape: the hot loop then only calls ready functions."""
    fn = table.get(key)
    if fn is None:
        fn = table[key] = make(key)
    return fn


class _Writer:
    """One conversion: holds the output buffer, the node counter and the value-node cache."""

    def __init__(self, model: ifcopenshell.file, base: str, lexicals: dict[object, str] | None) -> None:
        self.schema = model.schema_identifier.upper() if hasattr(model, "schema_identifier") else model.schema
        if self.schema.startswith("IFC4X3"):
            self.schema = "IFC4X3_ADD2"
        self.ns = ifcowl_namespace(self.schema)
        self.base = base
        self.model = model
        self.lexicals = lexicals or {}
        self.lines: list[str] = []
        self.iri: dict[int, str] = {}
        self.terms: dict[Shape, Term] = {}
        self.emitters: dict[Shape, Emit] = {}
        self.counter = 0

    def real(self, v: float) -> str:
        key = _NEG_ZERO if v == 0.0 and math.copysign(1.0, v) < 0 else v
        lex = self.lexicals.get(key)
        return lex if lex is not None else step_real(v)

    # -- terms: one compiled function per shape, value -> RDF term (or None) ------------
    def term(self, shape: Shape) -> Term:
        return _memo(self.terms, shape, self._compile_term)

    def _compile_term(self, shape: Shape) -> Term:
        iri = self.iri
        if isinstance(shape, EntityRef):
            return lambda v: iri.get(v.id())
        if isinstance(shape, Simple):
            return self._value_term(shape)
        if isinstance(shape, Enum):
            ns = shape.ns
            return lambda v: f"<{ns}{v}>" if isinstance(v, str) else None
        if isinstance(shape, Chain):
            return self._chain_term(shape)
        if isinstance(shape, Select):
            schema = self.schema

            def select(v: object) -> str | None:
                eid = v.id()
                if eid:
                    return iri.get(eid)
                return self.term(shape_of_declaration(v.is_a(), schema))(v.get_argument(0))

            return select
        return lambda v: None

    def _value_term(self, shape: Simple) -> Term:
        """Shared value nodes of one class: written on first use, then looked up by value."""
        prim = shape.primitive
        _, prop, dt = PRIMITIVES[prim]
        head = f"<{self.base}{shape.local}_"
        tail = f" {TYPE} <{shape.cls}> .\n"
        has = f" <{EXPRESS}{prop}> "
        end = f"^^<{XSD}{dt}> .\n" if dt else " .\n"
        by_value: dict[object, str] = {}
        lines = self.lines
        lexical = self._lexical(prim)
        number = prim == "number"

        def value(v: object) -> str | None:
            key = v
            if isinstance(v, float):
                if v == 0 and math.copysign(1.0, v) < 0:
                    key = _NEG_ZERO
                elif number:
                    key = (float, v)  # NUMBER 1 and 1. are spelled apart: keep them apart
            node = by_value.get(key)
            if node is None:
                lex = lexical(v)
                if lex is None:
                    return None
                self.counter += 1
                node = by_value[key] = f"{head}{self.counter}>"
                obj = lex if dt is None else f'"{_escape(lex)}"'
                lines.append(f"{node}{tail}{node}{has}{obj}{end}")
            return node

        return value

    def _lexical(self, prim: str) -> Callable[[object], str | None]:
        if prim == "logical":
            return lambda v: _LOGICAL.get(v, _UNKNOWN) if isinstance(v, bool) else _UNKNOWN
        if prim == "boolean":
            return lambda v: ("true" if v else "false") if isinstance(v, bool) else None
        if prim in ("real", "number"):
            # a NUMBER written as an integer token keeps that spelling
            return lambda v: str(v) if isinstance(v, int) else self.real(float(v))
        if prim == "integer":
            return lambda v: str(int(v))
        if prim == "binary":
            return lambda v: _bits_to_hex(str(v))
        return str

    def _chain_term(self, shape: Chain) -> Term:
        head = f"<{self.base}{shape.local}_"
        typed = f" {TYPE} <{shape.cls}> .\n"
        contents = f" {HAS_CONTENTS} "
        nxt = f" {HAS_NEXT} "
        lines = self.lines

        def chain(items: object) -> str | None:
            if not isinstance(items, tuple) or not items:
                return None
            element = self.term(shape.element)  # resolved lazily: shapes may nest
            n = len(items)
            first = self.counter + 1
            self.counter += n  # reserve the cells' numbers before their contents take any
            cells = [f"{head}{first + i}>" for i in range(n)]
            parts = []
            for i, x in enumerate(items):
                cell = cells[i]
                o = element(x)
                parts.append(f"{cell}{typed}")
                if o is not None:
                    parts.append(f"{cell}{contents}{o} .\n")
                if i + 1 < n:
                    parts.append(f"{cell}{nxt}{cells[i + 1]} .\n")
            lines.append("".join(parts))
            return cells[0]

        return chain

    # -- attribute emitters (compiled once per shape) ------------------------------------
    def emitter(self, shape: Shape) -> Emit:
        return _memo(self.emitters, shape, self._compile)

    def _compile(self, shape: Shape) -> Emit:
        out = self.lines
        iri = self.iri
        if isinstance(shape, EntityRef):  # the most common attribute: inlined

            def ref(s: str, p: str, v: object) -> None:
                o = iri.get(v.id())
                if o is not None:
                    out.append(f"{s} {p} {o} .\n")

            return ref
        if isinstance(shape, Repeated) and isinstance(shape.element, EntityRef):

            def refs(s: str, p: str, v: object) -> None:
                for x in v:
                    o = iri.get(x.id())
                    if o is not None:
                        out.append(f"{s} {p} {o} .\n")

            return refs
        if isinstance(shape, Repeated):
            element = self.term(shape.element)

            def members(s: str, p: str, v: object) -> None:
                for x in v:
                    o = element(x)
                    if o is not None:
                        out.append(f"{s} {p} {o} .\n")

            return members
        fn = self.term(shape)

        def single(s: str, p: str, v: object) -> None:
            o = fn(v)
            if o is not None:
                out.append(f"{s} {p} {o} .\n")

        return single

    # -- the whole model -----------------------------------------------------------------
    def header(self) -> None:
        b = f"<{self.base}>"
        self.lines.append(f"{b} {TYPE} <{OWL}Ontology> .\n{b} <{OWL}imports> <{self.ns}> .\n")

    def run(
        self,
        sink: Callable[[list[str]], None] | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> None:
        # One C++ call per entity type (3x cheaper than iterating the file), and one plan per
        # group. Types sorted by name so the same file always numbers generated nodes alike
        # (re-ingest then finds nothing changed).
        model = self.model
        groups = [(t, model.by_type(t, include_subtypes=False)) for t in sorted(model.types())]
        total = sum(len(g) for _, g in groups)
        base = self.base
        iri = self.iri
        for t, ents in groups:
            for e in ents:
                eid = e.id()
                iri[eid] = f"<{base}{t}_{eid}>"
        self.counter = max(iri, default=0)
        self.header()
        out = self.lines
        n = 0
        for t, ents in groups:
            ep = entity_plan(t, self.schema)
            typed = f" {TYPE} <{ep.cls}> .\n"
            plan = [(a.index, f"<{a.prop}>", self.emitter(a.shape)) for a in ep.attributes]
            for e in ents:
                s = iri[e.id()]
                out.append(f"{s}{typed}")
                get = e.get_argument
                try:
                    for i, p, em in plan:
                        v = get(i)
                        if v is not None:
                            em(s, p, v)
                except Exception:  # an unreadable record (e.g. a bad enum) keeps what it had
                    pass
                if sink is not None and len(out) >= _CHUNK:
                    sink(out)
                    out.clear()
            n += len(ents)
            if progress is not None:
                progress(n, total)
        if sink is not None and out:
            sink(out)
            out.clear()


def _lexicals_for(model: ifcopenshell.file, source: str | Path | None) -> dict[object, str] | None:
    return real_lexicals(source) if source is not None and Path(source).is_file() else None


def convert(
    model: ifcopenshell.file,
    base_iri: str,
    source: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> bytes:
    """The model as ifcOWL N-Triples. ``source``: the file it was read from (for REAL spellings)."""
    w = _Writer(model, base_iri, _lexicals_for(model, source))
    w.run(progress=progress)
    return "".join(w.lines).encode("utf-8")


def convert_to_file(
    model: ifcopenshell.file,
    base_iri: str,
    out: str | Path | IO[bytes],
    source: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Stream the N-Triples to ``out`` in chunks (bounded memory); returns bytes written."""
    w = _Writer(model, base_iri, _lexicals_for(model, source))
    written = 0

    def sink(lines: list[str], fh: IO[bytes]) -> None:
        nonlocal written
        data = "".join(lines).encode("utf-8")
        fh.write(data)
        written += len(data)

    if isinstance(out, str | Path):
        with open(out, "wb") as fh:
            w.run(sink=lambda lines: sink(lines, fh), progress=progress)
    else:
        w.run(sink=lambda lines: sink(lines, out), progress=progress)
    return written
