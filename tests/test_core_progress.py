"""Progress bars on stderr only for a terminal and without --quiet; ``bimloc --version``."""

from __future__ import annotations

import io
import sys
from importlib.metadata import version

import pytest
from rdflib import OWL, Graph, URIRef
from typer.testing import CliRunner

from bimloc import ontology
from bimloc.cli import app
from bimloc.core import progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def terminal(monkeypatch):
    """A stderr that is a terminal (set in the test body: pytest's capture resets sys.stderr
    between a fixture's set-up and the test)."""

    def attach() -> _Terminal:
        err = _Terminal()
        monkeypatch.setattr(sys, "stderr", err)
        return err

    yield attach
    progress.set_quiet(False)


def _run() -> None:
    with progress.bars(delay=0.0) as bar:
        bar("meshing", 3, 10)
        bar("writing the graph")


def test_bars_draw_on_a_terminal(capsys, terminal) -> None:
    err = terminal()
    _run()
    assert "meshing" in err.getvalue() and "writing the graph" in err.getvalue()
    assert capsys.readouterr().out == ""  # stdout stays the command's


def test_no_bars_when_quiet_or_piped(terminal, monkeypatch) -> None:
    err = terminal()
    progress.set_quiet(True)
    _run()
    assert err.getvalue() == ""
    progress.set_quiet(False)
    piped = io.StringIO()
    monkeypatch.setattr(sys, "stderr", piped)
    _run()
    assert piped.getvalue() == ""


def test_counted_bars_wait_for_the_delay(terminal) -> None:
    err = terminal()
    with progress.bars(delay=60.0) as bar:
        bar("quick", 1, 2)
    assert err.getvalue() == ""


def test_quiet_option_reaches_the_bars() -> None:
    try:
        res = CliRunner().invoke(app, ["--quiet", "models", "--store", "/nonexistent/store"])
        assert not progress.shown() and "--quiet" not in res.output
    finally:
        progress.set_quiet(False)


def test_version_names_package_ontology_and_schemas() -> None:
    res = CliRunner().invoke(app, ["--version"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0] == f"bimloc {version('bimloc')}"
    onto = Graph().parse(ontology.data_file("bimloc.ttl"))
    (info,) = onto.objects(URIRef("https://w3id.org/bimloc"), OWL.versionInfo)
    assert f"ontology https://w3id.org/bimloc {info}" in lines[1]
    assert all(s in res.output for s in ("IFC2X3", "IFC4X3_ADD2", "BCF 3.0", "GeoSPARQL"))
