"""``bimloc query | update | load | near | features`` against an on-disk store."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pyoxigraph as ox
import pytest
from typer.testing import CliRunner

from bimloc.cli import app
from bimloc.core.errors import BimlocError
from bimloc.query.cli import parse_binding
from bimloc.query.store import EmbeddedStore

SAMPLE = Path(__file__).resolve().parents[1] / "examples" / "queries" / "sample-map.trig"
PFX = "PREFIX bot: <https://w3id.org/bot#> PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>\n"
STOREYS = PFX + "SELECT ?s ?l WHERE { ?s a bot:Storey ; rdfs:label ?l } ORDER BY ?l"
runner = CliRunner()


def run(*args: str) -> str:
    r = runner.invoke(app, [str(a) for a in args], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return r.stdout


@pytest.fixture
def store(tmp_path: Path) -> Path:
    d = tmp_path / "store"
    run("load", SAMPLE, "--store", d)
    return d


def count(store: Path) -> int:
    s = EmbeddedStore(store)
    n = sum(1 for _ in s.quads())
    s.close()
    return n


def test_query_formats_are_the_standard_ones(store: Path) -> None:
    j = json.loads(run("query", "--store", store, "-e", STOREYS, "--format", "json"))
    assert [b["l"]["value"] for b in j["results"]["bindings"]] == ["Level 0", "Level 1"]
    xml = run("query", "--store", store, "-e", STOREYS, "--format", "xml")
    assert xml.startswith("<?xml") and "sparql-results#" in xml
    csv_out = run("query", "--store", store, "-e", STOREYS, "--format", "csv").splitlines()
    assert csv_out[0] == "s,l" and csv_out[1].endswith(",Level 0")
    tsv = run("query", "--store", store, "-e", STOREYS, "--format", "tsv").splitlines()
    assert tsv[0] == "?s\t?l" and tsv[1].endswith('\t"Level 0"')
    table = run("query", "--store", store, "-e", STOREYS)
    assert "Level 1" in table and "2 row(s)" in table


def test_query_from_file_and_graph_results(store: Path, tmp_path: Path) -> None:
    rq = tmp_path / "q.rq"
    rq.write_text(PFX + "CONSTRUCT { ?s rdfs:label ?l } WHERE { ?s a bot:Storey ; rdfs:label ?l }")
    ttl = run("query", "--store", store, rq, "--format", "ttl")
    triples = list(ox.parse(ttl.encode(), ox.RdfFormat.TURTLE))
    assert {t.object.value for t in triples} == {"Level 0", "Level 1"}
    nt = run("query", "--store", store, rq, "--format", "nt")
    assert len(nt.strip().splitlines()) == 2


def test_bind_values_are_terms(store: Path) -> None:
    out = run("query", "--store", store, "-e", STOREYS, "--format", "json", "--bind", 'l="Level 1"')
    assert [b["l"]["value"] for b in json.loads(out)["results"]["bindings"]] == ["Level 1"]
    evil = '"Level 1" } ; DROP ALL ; #'
    out = run("query", "--store", store, "-e", STOREYS, "--format", "json", "--bind", f"l={evil}")
    assert json.loads(out)["results"]["bindings"] == []


def test_parse_binding_reads_one_term_only() -> None:
    assert parse_binding("x=<http://a>") == ("x", ox.NamedNode("http://a"))
    assert parse_binding("x=12")[1].datatype.value.endswith("#integer")
    assert parse_binding('x="a"@en')[1] == ox.Literal("a", language="en")
    assert parse_binding("x=<http://a> . <http://b> <http://c> <http://d>") == (
        "x",
        ox.Literal("<http://a> . <http://b> <http://c> <http://d>"),
    )
    with pytest.raises(BimlocError):
        parse_binding("no-equals-sign")


def test_update_then_query(store: Path) -> None:
    run("update", "--store", store, "-e", "INSERT DATA { GRAPH <urn:g> { <urn:a> <urn:b> 'c' } }")
    out = run("query", "--store", store, "-f", "csv", "-e", "SELECT ?o WHERE { GRAPH <urn:g> { ?s ?p ?o } }")
    assert out.splitlines()[1] == "c"


def csv_rows(store: Path, query: str) -> list[str]:
    """The rows of ``bimloc query -f csv`` (header dropped)."""
    return run("query", "--store", store, "-f", "csv", "-e", query).splitlines()[1:]


@pytest.mark.parametrize(
    ("suffix", "fmt"),
    [
        (".ttl", ox.RdfFormat.TURTLE),
        (".nt", ox.RdfFormat.N_TRIPLES),
        (".rdf", ox.RdfFormat.RDF_XML),
        (".jsonld", ox.RdfFormat.JSON_LD),
    ],
)
def test_load_triple_formats_into_a_graph(tmp_path: Path, suffix: str, fmt: ox.RdfFormat) -> None:
    f = tmp_path / f"data{suffix}"
    f.write_bytes(
        ox.serialize([ox.Triple(ox.NamedNode("urn:a"), ox.NamedNode("urn:b"), ox.Literal("c"))], format=fmt)
    )
    run("load", f, "--store", tmp_path / "s", "--graph", "urn:g")
    assert csv_rows(tmp_path / "s", "SELECT ?o WHERE { GRAPH <urn:g> { ?s ?p ?o } }") == ["c"]


def test_load_quads_keeps_their_graphs(tmp_path: Path) -> None:
    f = tmp_path / "d.nq"
    f.write_text("<urn:a> <urn:b> <urn:c> <urn:g1> .\n<urn:a> <urn:b> <urn:d> <urn:g2> .\n")
    run("load", f, "--store", tmp_path / "s")
    assert csv_rows(tmp_path / "s", "SELECT ?g WHERE { GRAPH ?g { ?s ?p ?o } } ORDER BY ?g") == [
        "urn:g1",
        "urn:g2",
    ]


def test_bad_file_leaves_the_store_as_it_was(store: Path, tmp_path: Path) -> None:
    before = count(store)
    bad = tmp_path / "bad.ttl"
    bad.write_text("<urn:a> <urn:b> <urn:c> .\n<urn:a> <urn:b> \n")
    r = runner.invoke(app, ["load", str(bad), "--store", str(store)])
    assert isinstance(r.exception, BimlocError)
    assert "bad.ttl" in str(r.exception) and "line 3" in str(r.exception)
    assert count(store) == before


def test_near_json(store: Path) -> None:
    out = json.loads(
        run(
            "near",
            "--store",
            store,
            "--storey",
            "Level 0",
            "--pose",
            "1",
            "1",
            "0",
            "--radius",
            "3",
            "--format",
            "json",
        )
    )
    assert [r["feature"].rsplit("/", 1)[1] for r in out] == ["w10", "w11", "c1"]
    assert out[0]["distance"] == pytest.approx(1.0) and out[0]["ifcClass"] == "IfcWall"
    assert out[0]["wkt"] == "LINESTRING (0 0, 10 0)"


def test_features_disable_list_undo(store: Path) -> None:
    out = run("features", "disable", "--store", store, "--class", "IfcColumn", "--agent", "carol")
    assert "disabled 1 feature(s)" in out
    listed = json.loads(run("features", "list", "--store", store, "--class", "IfcColumn", "--format", "json"))
    assert [r["state"] for r in listed] == ["disabled"]
    hist = json.loads(run("features", "list", "--store", store, "--history", "--format", "json"))
    assert hist[0]["agentName"] == "carol" and hist[0]["action"] == "disable"
    run("features", "undo", "--store", store)
    listed = json.loads(run("features", "list", "--store", store, "--class", "IfcColumn", "--format", "json"))
    assert [r["state"] for r in listed] == ["on"]


def test_syntax_error_is_one_line_with_line_and_column(store: Path) -> None:
    """Through the real entry point: exit 2, message names line and column, no traceback."""
    r = subprocess.run(
        [
            str(Path(sys.executable).with_name("bimloc")),
            "query",
            "--store",
            str(store),
            "-e",
            "SELECT *\nWHERE { ?s ?p }",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 2
    assert re.match(r"bimloc: error: SPARQL syntax error at line 2, column \d+: ", r.stderr)
    assert "Traceback" not in r.stderr


def test_store_busy_is_said_clearly(store: Path) -> None:
    holder = EmbeddedStore(store)  # this process owns it now
    try:
        r = runner.invoke(
            app, ["update", "--store", str(store), "-e", "INSERT DATA { <urn:a> <urn:b> <urn:c> }"]
        )
        assert "in use by another process" in str(r.exception)
    finally:
        holder.close()


def test_reading_a_missing_store_is_an_error_not_an_empty_store(tmp_path: Path) -> None:
    r = runner.invoke(app, ["query", "--store", str(tmp_path / "typo"), "-e", "ASK {}"])
    assert isinstance(r.exception, BimlocError) and "no store here" in str(r.exception)
    assert not (tmp_path / "typo").exists()


def test_an_output_path_that_cannot_be_written_is_one_line(tmp_path: Path) -> None:
    """The file system's refusal is the user's to fix: one line naming the path, no traceback
    (here from a writer that is not bimloc's own, as ``main`` turns any OSError into one line)."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = blocker / "model.nt"  # a file under a file
    example = Path(__file__).resolve().parents[1] / "examples" / "building.ifc"
    p = subprocess.run(
        [sys.executable, "-m", "bimloc", "ifcowl", str(example), "-o", str(out)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    errors = [line for line in p.stderr.splitlines() if line.startswith("bimloc: error:")]
    assert errors == [f"bimloc: error: {out}: Not a directory"], p.stderr


def test_a_position_that_is_not_a_number_is_refused(store: Path) -> None:
    r = runner.invoke(app, ["near", "--store", str(store), "--storey", "Level 0", "--pose", "nan", "1", "0"])
    assert isinstance(r.exception, BimlocError) and "finite" in str(r.exception), r.exception


def test_an_export_option_of_another_format_is_refused(store: Path) -> None:
    r = runner.invoke(app, ["export", "--store", str(store), "--format", "ttl", "--storey", "Level 0"])
    assert isinstance(r.exception, BimlocError) and "--format nav2" in str(r.exception), r.exception
