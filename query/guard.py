"""What a user's SPARQL text may do, decided on its parse, not on a hand-written lexer.

Two checks run in a query worker (:mod:`bimloc.query.workers`) before pyoxigraph sees the text:

- :func:`nesting_depth`, linear in the text: pyoxigraph's recursive parser overflows its stack on
  a few thousand nested brackets, so texts nested deeper than a limit are refused before any
  parser runs. It skips strings, IRIs and comments as the SPARQL lexical grammar writes them; a
  text that fools it (``<`` read as an IRI where pyoxigraph reads less-than) can at worst crash
  the worker it runs in, which is replaced.
- :func:`refuse_remote_access`, on rdflib's parse tree of the text (SPARQL 1.1 grammar): a
  ``SERVICE`` pattern or a ``LOAD`` anywhere is refused unless enabled. Text rdflib cannot
  parse is refused too (fail closed), with pyoxigraph's own syntax error when pyoxigraph
  rejects it as well. This check is the readable first line; the guarantee is the worker's
  network block (:mod:`bimloc.query.sandbox`), which holds even if the two parsers read a text
  differently.
"""

from __future__ import annotations

import re
import sys
from functools import lru_cache

import pyoxigraph as ox

from bimloc.core.errors import BimlocError
from bimloc.query.sparqltext import describe_syntax_error

# Tokens that can hold brackets without nesting (strings, IRIs, comments) and the brackets.
_SCAN = re.compile(
    r'''"""(?:[^"\\]|\\.|"(?!""))*"""|\'\'\'(?:[^'\\]|\\.|'(?!\'\'))*\'\'\''''
    r"""|"(?:[^"\\\n]|\\.)*"|'(?:[^'\\\n]|\\.)*'"""
    r"""|<[^<>"{}|^`\\\x00-\x20]*>|\#[^\n]*|(?P<open>[{(\[])|(?P<close>[})\]])""",
    re.DOTALL,
)
# rdflib's pyparsing grammar recurses a few dozen Python frames per nesting level.
_RECURSION_LIMIT = 20_000
_REFUSED = {"ServiceGraphPattern": "SERVICE (federated query)", "Load": "LOAD"}


class QueryRefusedError(BimlocError):
    """The text asks for something this endpoint does not do (or cannot check)."""


def nesting_depth(text: str) -> int:
    """The deepest bracket nesting (``{ ( [`` together) outside strings, IRIs and comments.

    One regex pass: every match is a whole string, IRI, comment or one bracket, and no
    alternative scans past the next delimiter of its kind, so the cost is linear in ``text``."""
    depth = deepest = 0
    for m in _SCAN.finditer(text):
        if m.group("open"):
            depth += 1
            deepest = max(deepest, depth)
        elif m.group("close"):
            depth = max(depth - 1, 0)
    return deepest


def check_depth(text: str, limit: int) -> None:
    """Refuse ``text`` nested deeper than ``limit`` brackets (before any parser sees it)."""
    d = nesting_depth(text)
    if d > limit:
        raise QueryRefusedError(f"query nested {d} brackets deep; this endpoint allows at most {limit}")


def _node_names(tree: object) -> set[str]:
    """Names of every rdflib ``CompValue`` in a parse tree (iterative: trees can be deep)."""
    from rdflib.plugins.sparql.parserutils import CompValue

    names: set[str] = set()
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, str):  # terms (URIRef, Literal, Variable) are str subclasses
            continue
        if isinstance(node, CompValue):
            names.add(node.name)
            stack.extend(node.values())
        elif isinstance(node, dict):
            stack.extend(node.values())
        elif isinstance(node, list | tuple) or hasattr(node, "asList"):
            stack.extend(node)
    return names


@lru_cache(maxsize=1024)
def operations(text: str, update: bool) -> frozenset[str]:
    """The grammar productions rdflib finds in ``text`` (cached: robots repeat their queries).

    Raises
    ------
    QueryRefusedError
        When rdflib cannot parse the text (the message says whether pyoxigraph can).
    """
    from rdflib.plugins.sparql import parser

    sys.setrecursionlimit(max(sys.getrecursionlimit(), _RECURSION_LIMIT))
    try:
        tree = parser.parseUpdate(text) if update else parser.parseQuery(text)
    except RecursionError:
        raise QueryRefusedError("query is nested too deeply to check") from None
    except Exception as exc:  # pyparsing's ParseException and rdflib's own errors
        pyoxigraph_syntax(text, update)
        raise QueryRefusedError(
            f"query uses syntax this endpoint cannot check, so it is refused ({str(exc).splitlines()[0][:160]})"
        ) from None
    return frozenset(_node_names(tree))


def pyoxigraph_syntax(text: str, update: bool) -> None:
    """Raise pyoxigraph's own syntax error for ``text`` if it has one (on an empty store)."""
    try:
        empty = ox.Store()
        if update:
            empty.update(text)
        else:
            empty.query(text)
    except SyntaxError as exc:
        raise BimlocError(describe_syntax_error(exc, text)) from None
    except Exception:  # it parsed; evaluating on an empty store failed (network denied etc.)
        return


def refuse_remote_access(
    text: str, update: bool, allow_load: bool = False, allow_service: bool = False
) -> None:
    """Refuse ``SERVICE`` (the engine would fetch any URL) and ``LOAD`` (URLs and files) as
    rdflib parses ``text``; refuse text it cannot parse."""
    found = operations(text, update)
    allowed = {"ServiceGraphPattern": allow_service, "Load": allow_load}
    for name, what in _REFUSED.items():
        if name in found and not allowed[name]:
            raise QueryRefusedError(f"{what} is disabled on this endpoint")
