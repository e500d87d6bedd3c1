"""Fuzz of the endpoint's promise that no query or update reaches the network.

Query and update texts are generated from a subset of the SPARQL 1.1 grammar (query forms,
group patterns with OPTIONAL/UNION/MINUS/FILTER/BIND/VALUES, nested groups, expressions with
``<`` and ``>``, update operations) with ``SERVICE`` clauses and ``LOAD`` operations aimed at a
loopback canary, written with the tricks that fooled the old guard: ``<`` as less-than before
the keyword, ``#`` comments holding ``>`` or ``<``, strings holding brackets and ``#``,
keyword case, ``\\u`` escapes, relative IRIs under ``BASE``, prefixed names. Every text is
sent to a live ``bimloc serve``; the canary must receive nothing and no request may crash a
worker (500). ``BIMLOC_FUZZ_EXAMPLES`` sets the number of texts (default 150).
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from security_util import AUTH, Canary, Live, canary, make_store, serving

EXAMPLES = int(os.environ.get("BIMLOC_FUZZ_EXAMPLES", "150"))


@pytest.fixture(scope="module")
def target(tmp_path_factory) -> Iterator[tuple[Live, Canary]]:
    store = make_store(tmp_path_factory.mktemp("fuzz") / "store")
    with canary() as c, serving(store, "timeout_s = 3.0\nworkers = 2") as srv:
        yield srv, c


SPACE = st.sampled_from([" ", "\n", "\t", " #>\n", " # <\n", "#}\n", " # SERVICE <x>\n", "  "])
VAR = st.sampled_from(["?s", "?p", "?o", "?x", "?y", "$z"])
LITERAL = st.sampled_from(["1", '"#"', "'<'", '"}"', '"""a\n#>"""', '"\\u0053ERVICE"', "2.5", "true"])
SERVICE_WORD = st.sampled_from(["SERVICE", "service", "SeRvIcE", "SERVICE SILENT", "\\u0053ERVICE"])
# Text put just before a SERVICE keyword: the finding's less-than/comment trick and relatives.
TRICK = st.sampled_from(
    [
        "",
        "FILTER(?x<?y)",
        "FILTER(?x<?y)#>\n",
        "FILTER(?x < ?y) ",
        "FILTER(?x<?y)SERVICE#>\n",
        "# <\n",
        "<urn:a> ",
    ]
)


def targets(port: int) -> st.SearchStrategy[tuple[str, str]]:
    """(prologue, IRI text) pairs that all name the canary."""
    base = f"http://127.0.0.1:{port}/"
    return st.sampled_from(
        [
            ("", f"<{base}anything>"),
            ("", f"<{base}\\u0061nything>"),
            ("", f"<HTTP://127.0.0.1:{port}/x>"),
            ("", f"<http://localhost:{port}/x>"),
            (f"BASE <{base}>\n", "<rel>"),
            (f"PREFIX c: <{base}>\n", "c:x"),
            (f"PREFIX : <{base}>\n", ":"),
        ]
    )


def expressions() -> st.SearchStrategy[str]:
    leaf = st.one_of(VAR, LITERAL)
    return st.recursive(
        leaf,
        lambda inner: st.one_of(
            st.tuples(inner, st.sampled_from(["<", ">", "<=", "=", "!="]), inner).map(
                lambda t: f"{t[0]}{t[1]}{t[2]}"
            ),
            inner.map(lambda e: f"({e})"),
            inner.map(lambda e: f"STR({e})"),
        ),
        max_leaves=4,
    )


def groups(service: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """Group graph patterns; ``service`` draws a whole SERVICE clause."""
    triple = st.tuples(VAR, VAR, st.one_of(VAR, LITERAL)).map(lambda t: f"{t[0]} {t[1]} {t[2]} .")
    element_leaf = st.one_of(
        triple,
        expressions().map(lambda e: f"FILTER({e})"),
        st.tuples(expressions(), VAR).map(lambda t: f"BIND({t[0]} AS {t[1]}x)"),
        st.lists(LITERAL, min_size=1, max_size=3).map(lambda vs: "VALUES ?v { " + " ".join(vs) + " }"),
        service,
    )

    def wrap(items: list[str], sep: str) -> str:
        return "{" + sep + sep.join(items) + sep + "}"

    return st.recursive(
        st.tuples(st.lists(element_leaf, max_size=3), SPACE).map(lambda t: wrap(*t)),
        lambda inner: st.one_of(
            st.tuples(st.lists(st.one_of(element_leaf, inner), max_size=3), SPACE).map(lambda t: wrap(*t)),
            inner.map(lambda g: "{ OPTIONAL " + g + " }"),
            st.tuples(inner, inner).map(lambda t: "{ " + t[0] + " UNION " + t[1] + " }"),
            st.tuples(inner, inner).map(lambda t: "{ ?s ?p ?o MINUS " + t[0] + " " + t[1] + " }"),
        ),
        max_leaves=5,
    )


# Query and update forms around a group pattern (WHERE_).
FORMS = {
    "select": ("query", "SELECT * WHERE WHERE_"),
    "ask": ("query", "ASK WHERE_"),
    "construct": ("query", "CONSTRUCT { ?s ?p ?o } WHERE WHERE_"),
    "describe": ("query", "DESCRIBE ?s WHERE WHERE_"),
    "insert": ("update", "INSERT { GRAPH <urn:fuzz> { ?s ?p ?o } } WHERE WHERE_"),
    "delete": ("update", "DELETE { ?s ?p ?o } WHERE WHERE_"),
}


@st.composite
def texts(draw, port: int) -> tuple[str, str]:
    """("query"|"update", text) aimed at the canary on ``port``."""
    prologue, iri = draw(targets(port))
    plain = st.tuples(TRICK, SERVICE_WORD, SPACE).map(lambda t: f"{t[0]}{t[1]}{t[2]}{iri} {{ ?s ?p ?o }}")
    # The finding's shape: the keyword inside what a lexer may take for one IRI token.
    hidden = st.tuples(
        VAR, VAR, st.sampled_from(["SERVICE", "service", "SeRvIcE"]), st.sampled_from(["\n", "\r\n"])
    ).map(
        lambda t: (
            f"BIND(1 AS {t[0]}) BIND(2 AS {t[1]}) FILTER({t[0]}<{t[1]}){t[2]}#>{t[3]}{iri}{{ ?s ?p ?o }}"
        )
    )
    service = st.one_of(plain, hidden)
    where = draw(groups(service))
    if not draw(st.booleans()):  # make sure a SERVICE is in there at least once
        where = "{ " + draw(service) + " " + where + " }"
    kind = draw(st.sampled_from([*FORMS, "load", "seq"]))
    if kind in FORMS:
        op, template = FORMS[kind]
        return op, prologue + template.replace("WHERE_", where)
    load = draw(st.sampled_from(["LOAD", "load", "LOAD SILENT", "\\u004cOAD"]))
    op = f"{load} {iri} INTO GRAPH <urn:fuzz>"
    if kind == "seq":
        op = f"INSERT DATA {{ <urn:a> <urn:b> 1 }} ;{draw(SPACE)}{op}"
    return "update", prologue + op


@pytest.mark.slow
def test_no_generated_text_reaches_the_canary(target: tuple[Live, Canary]) -> None:
    live, c = target

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(texts(c.port), st.sampled_from(["get", "form", "body"]))
    def probe(op_text: tuple[str, str], how: str) -> None:
        op, text = op_text
        with httpx.Client(timeout=30) as client:
            if op == "update":
                if how == "body":
                    r = client.post(
                        live.sparql,
                        content=text,
                        headers={**AUTH, "Content-Type": "application/sparql-update"},
                    )
                else:
                    r = client.post(live.sparql, data={"update": text}, headers=AUTH)
            elif how == "get":
                r = client.get(live.sparql, params={"query": text})
            elif how == "form":
                r = client.post(live.sparql, data={"query": text})
            else:
                r = client.post(
                    live.sparql, content=text, headers={"Content-Type": "application/sparql-query"}
                )
        assert c.hits == [], f"the canary was reached by: {text!r}"
        contained = r.status_code == 503 and "memory limit" in r.text
        assert r.status_code < 500 or r.status_code == 503, (r.status_code, r.text, text)
        if contained:  # a generated cross product outgrew its worker: the server must stay up
            assert httpx.get(live.sparql, params={"query": "ASK {}"}, timeout=30).status_code == 200

    probe()
    assert c.settle(0.5) == []
    assert httpx.get(live.sparql, params={"query": "ASK {}"}, timeout=30).status_code == 200


def _lexer_guard(text: str) -> None:
    """The hand-written guard the endpoint once used (the control's subject): refuse a text
    with the word SERVICE or LOAD among its tokens, as written or with ``\\u`` escapes decoded."""
    from bimloc.core.errors import BimlocError
    from bimloc.query.sparqltext import tokens

    def words(t: str) -> set[str]:
        return {tok.text.upper() for tok in tokens(t) if tok.kind == "word"}

    decoded = re.sub(r"\\u([0-9A-Fa-f]{4})|\\U([0-9A-Fa-f]{8})", lambda m: chr(int(m[1] or m[2], 16)), text)
    if {"SERVICE", "LOAD"} & (words(text) | words(decoded)):
        raise BimlocError("refused by the lexer guard")


def test_the_generator_finds_what_the_old_lexer_guard_let_through() -> None:
    """Control: the same generator, run against a bare pyoxigraph behind the hand-written
    lexer guard the endpoint used before, produces texts that pass that guard and reach the
    canary. So the fuzz test above would have caught finding 1."""
    import pyoxigraph as ox

    from bimloc.core.errors import BimlocError

    escaped: list[str] = []
    with canary() as c:
        store = ox.Store()

        @settings(max_examples=300, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(texts(c.port))
        def probe(op_text: tuple[str, str]) -> None:
            op, text = op_text
            try:
                _lexer_guard(text)
            except BimlocError:
                return
            before = len(c.hits)
            try:
                if op == "update":
                    store.update(text)
                else:
                    res = store.query(text)
                    if not isinstance(res, ox.QueryBoolean):
                        list(res)
            except Exception:  # syntax errors, and the canary hanging up
                pass
            if len(c.settle(0.05)) > before:
                escaped.append(text)

        probe()
    print(f"{len(escaped)} generated texts passed the old guard and reached the canary")
    assert escaped, "no generated text got past the old guard to the canary"
