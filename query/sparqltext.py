"""Just enough SPARQL lexing to report and bind queries without a parser.

pyoxigraph exposes no query algebra to Python, so two jobs are done on tokens (comments,
strings and IRIs skipped as the SPARQL grammar defines them): turning pyoxigraph's
``error at L:C`` into a message that names line and column, and binding terms for a remote
endpoint (a ``VALUES`` block at the start of each ``WHERE`` group, with the terms serialised by
pyoxigraph: never user text). Refusing ``SERVICE``/``LOAD`` is not a lexer's job: that is
:mod:`bimloc.query.guard`, on a parse of the text.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import pyoxigraph as ox

from bimloc.core.errors import BimlocError

_TOKEN = re.compile(
    r"""
    (?P<ws>\s+)
  | (?P<comment>\#[^\n]*)
  | (?P<string>\"\"\"(?:[^\\]|\\.)*?\"\"\"|'''(?:[^\\]|\\.)*?'''|"(?:[^"\\\n]|\\.)*"|'(?:[^'\\\n]|\\.)*')
  | (?P<iri><[^<>"{}|^`\\\x00-\x20]*>)
  | (?P<var>[?$][\w\u00b7]+)
  | (?P<pname>(?:[^\W\d][\w.-]{0,127})?:(?:[\w.:%-]|\\.)*|_:[\w.-]+)
  | (?P<word>[^\W\d]\w*)
  | (?P<other>.)
    """,
    re.VERBOSE | re.DOTALL,
)
_POSITION = re.compile(r"error at (\d+):(\d+)")


@dataclass(frozen=True, slots=True)
class Token:
    """One significant token of a SPARQL text: its kind (a group of ``_TOKEN``), text and offset."""

    kind: str
    text: str
    start: int


def tokens(text: str) -> Iterator[Token]:
    """Significant tokens (no whitespace or comments) with their offsets."""
    for m in _TOKEN.finditer(text):
        kind = m.lastgroup or "other"
        if kind not in ("ws", "comment"):
            yield Token(kind, m.group(), m.start())


def describe_syntax_error(exc: BaseException, text: str) -> str:
    """``SPARQL syntax error at line L, column C: ...`` plus the line and a caret."""
    msg = str(exc).split("\n")[0]
    m = _POSITION.search(msg)
    if not m:
        return f"SPARQL syntax error: {msg}"
    line, col = int(m.group(1)), int(m.group(2))
    detail = msg[m.end() :].lstrip(": ")
    if len(detail) > 160:
        detail = detail[:157] + "..."
    lines = text.splitlines()
    src = lines[line - 1] if 0 < line <= len(lines) else ""
    caret = f"\n  {src}\n  {' ' * max(col - 1, 0)}^" if src.strip() else ""
    return f"SPARQL syntax error at line {line}, column {col}: {detail}{caret}"


def query_form(text: str) -> str:
    """SELECT, ASK, CONSTRUCT or DESCRIBE (the first such keyword), else UPDATE."""
    for t in tokens(text):
        if t.kind == "word" and t.text.upper() in ("SELECT", "ASK", "CONSTRUCT", "DESCRIBE"):
            return t.text.upper()
    return "UPDATE"


def has_from(text: str) -> bool:
    """Whether a query names its own dataset (``FROM``/``FROM NAMED``; a reserved word that
    appears nowhere else in SPARQL)."""
    return any(t.kind == "word" and t.text.upper() == "FROM" for t in tokens(text))


def with_using(text: str, default: tuple[str, ...] | None, named: tuple[str, ...] | None) -> str:
    """The update with the protocol's ``using-graph-uri``/``using-named-graph-uri`` as ``USING``
    / ``USING NAMED`` clauses before the ``WHERE`` of each ``DELETE``/``INSERT ... WHERE``
    operation (what the protocol says they mean). An update that names its own dataset
    (``USING``, ``WITH``) is refused, as the protocol requires."""
    if default is None and named is None:
        return text
    toks = list(tokens(text))
    spots: list[int] = []
    depth = 0
    for i, t in enumerate(toks):
        word = t.text.upper() if t.kind == "word" else ""
        if t.text == "{":
            depth += 1
        elif t.text == "}":
            depth -= 1
        elif depth == 0 and word in ("USING", "WITH"):
            raise BimlocError(f"the update has its own {word} clause and using-graph-uri parameters")
        elif depth == 0 and word == "WHERE" and not (i and toks[i - 1].text.upper() == "DELETE"):
            spots.append(t.start)
    clause = "".join(f"USING {ox.NamedNode(g)} " for g in default or ())
    clause += "".join(f"USING NAMED {ox.NamedNode(g)} " for g in named or ())
    for at in reversed(spots):
        text = text[:at] + clause + text[at:]
    return text


def _term_text(name: str, term: ox.NamedNode | ox.Literal | ox.BlankNode) -> str:
    if isinstance(term, ox.BlankNode) or not isinstance(term, ox.NamedNode | ox.Literal):
        raise BimlocError(f"binding ?{name}: only IRIs and literals can be sent to a remote endpoint")
    return str(term)  # pyoxigraph's N-Triples form: one escaped token


def _where_groups(toks: list[Token]) -> list[int]:
    """Offsets just after the ``{`` that opens each WHERE group at the top level."""
    out: list[int] = []
    depth = 0
    parens = 0
    form = None
    want_group = False
    for i, t in enumerate(toks):
        word = t.text.upper() if t.kind == "word" else ""
        if word in ("SELECT", "ASK", "DESCRIBE", "CONSTRUCT") and depth == 0 and form is None:
            form = word
            want_group = word != "CONSTRUCT" or (i + 1 < len(toks) and toks[i + 1].text == "WHERE")
            continue
        if word == "WHERE" and depth == 0:
            want_group = True
            continue
        if t.text == "(":
            parens += 1
        elif t.text == ")":
            parens -= 1
        elif t.text == "{":
            if want_group and depth == 0 and parens == 0:
                out.append(t.start + 1)
                want_group = False
            depth += 1
        elif t.text == "}":
            depth -= 1
        elif t.text == ";" and depth == 0:
            form = None  # next operation of an update request
    return out


def bind_values(text: str, bindings: Mapping[str, ox.NamedNode | ox.Literal | ox.BlankNode] | None) -> str:
    """The query/update with each binding as a one-row ``VALUES`` at the start of its WHERE
    group(s): the same solutions as pyoxigraph's substitutions for the queries bimloc writes."""
    if not bindings:
        return text
    names = [n.lstrip("?$") for n in bindings]
    row = " ".join(_term_text(n, bindings[k]) for n, k in zip(names, bindings, strict=True))
    block = f" VALUES ({' '.join('?' + n for n in names)}) {{ ({row}) }} "
    spots = _where_groups(list(tokens(text)))
    if not spots:
        raise BimlocError("bindings need a WHERE clause to bind into")
    for at in reversed(spots):
        text = text[:at] + block + text[at:]
    return text
