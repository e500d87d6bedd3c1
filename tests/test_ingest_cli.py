"""``bimloc ingest`` / ``ifcowl`` / ``models``: bad input, atomicity, re-ingest."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pyoxigraph as ox
import pytest
from conftest import shared

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.ingest import catalog, pipeline
from bimloc.ingest.reader import length_unit_scale, open_ifc
from bimloc.query import commit as store_commit
from bimloc.query.open import open_store

BIMLOC = Path(sys.executable).parent / "bimloc"

TINY = """ISO-10303-21;
HEADER;
FILE_DESCRIPTION(('ViewDefinition [CoordinationView]'),'2;1');
FILE_NAME('tiny.ifc','2026-01-01T00:00:00',(''),(''),'','','');
FILE_SCHEMA(('{schema}'));
ENDSEC;
DATA;
#1=IFCPROJECT('0YvctVUKr0kugbFTf53O9L',$,'Tiny',$,$,$,$,(#5),#2);
#2=IFCUNITASSIGNMENT((#3));
#3=IFCSIUNIT(*,.LENGTHUNIT.,.MILLI.,.METRE.);
#4=IFCCARTESIANPOINT((0.,0.,0.));
#5=IFCGEOMETRICREPRESENTATIONCONTEXT($,'Model',3,1.E-05,#6,$);
#6=IFCAXIS2PLACEMENT3D(#4,$,$);
ENDSEC;
END-ISO-10303-21;
"""


def tiny(tmp_path: Path, name: str = "tiny", schema: str = "IFC4") -> Path:
    p = tmp_path / f"{name}.ifc"
    p.write_text(TINY.format(schema=schema))
    return p


@dataclass
class FakeMap:
    ntriples: bytes
    summary: dict


@pytest.fixture
def fake_map(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stand-in robot map (the real builder meshes geometry: seconds per model)."""

    def build(model, model_id: str, progress=None) -> FakeMap:
        s = f"<{ontology.model_base(model_id)}storey>"
        return FakeMap(
            f"{s} <{ontology.RDF}type> <{ontology.BOT}Storey> .\n".encode(), {"elements": {}, "features": {}}
        )

    monkeypatch.setattr(pipeline, "robot_map", build)


def _bad_inputs(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = tiny(tmp_path, "good").read_bytes()
    cases = {
        "empty": (b"", "empty"),
        "not_ifc": (b"PK\x03\x04 this is a zip, not STEP", "not an IFC file"),
        "truncated": (good[: len(good) // 2], "truncated"),
        "rc2": (TINY.format(schema="IFC4X3_RC2").encode(), "unsupported IFC schema 'IFC4X3_RC2'"),
        "ifc4x3": (TINY.format(schema="IFC4X3").encode(), "unsupported IFC schema 'IFC4X3'"),
    }
    out = {}
    for name, (data, msg) in cases.items():
        p = tmp_path / f"{name}.ifc"
        p.write_bytes(data)
        out[name] = (p, msg)
    out["missing"] = (tmp_path / "nope.ifc", "file not found")
    return out


@pytest.mark.parametrize("case", ["empty", "not_ifc", "truncated", "rc2", "ifc4x3", "missing"])
def test_open_ifc_rejects(tmp_path: Path, case: str) -> None:
    path, msg = _bad_inputs(tmp_path)[case]
    with pytest.raises(BimlocError) as e:
        open_ifc(path)
    assert msg in str(e.value) and str(path) in str(e.value)


@pytest.mark.parametrize("case", ["truncated", "not_ifc", "rc2", "empty"])
def test_cli_bad_input_one_line_error(tmp_path: Path, case: str) -> None:
    path, msg = _bad_inputs(tmp_path)[case]
    r = subprocess.run(
        [str(BIMLOC), "ingest", str(path), "--store", str(tmp_path / "store")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and msg in lines[0] and str(path) in lines[0], r.stderr
    assert "Traceback" not in r.stderr + r.stdout


def _dump(store_dir: Path) -> set[str]:
    st = ox.Store.read_only(str(store_dir))
    return {str(q) for q in st}


def test_unit_scale(tmp_path: Path) -> None:
    assert length_unit_scale(open_ifc(tiny(tmp_path))) == pytest.approx(0.001)


def test_ingest_then_reingest_replaces(tmp_path: Path, fake_map: None) -> None:
    store = tmp_path / "store"
    src = tiny(tmp_path)
    calls: list[tuple[str, int, int]] = []
    first = pipeline.run_ingest(src, store, progress=lambda *a: calls.append(a))
    assert first.path == "bulk"
    assert calls[-1] == ("ifcOWL", 6, 6)  # the progress bar's last word: all 6 entities done
    before = _dump(store)
    second = pipeline.run_ingest(src, store)
    assert second.path == "diff"
    after = _dump(store)
    assert len(after) == len(before)  # no duplicates: same graphs, a new timestamp only
    assert all("generatedAtTime" in q for q in after - before)  # same second: no change at all
    st = open_store(store)
    try:
        models = catalog.list_models(st)
        assert [m.label for m in models] == ["tiny"]
        assert set(models[0].graphs) == {ontology.ifcowl_graph("tiny"), ontology.map_graph("tiny")}
        assert models[0].triples == sum(first.triples.values())
    finally:
        st.close()


def test_reingest_changed_model_replaces_content(tmp_path: Path, fake_map: None) -> None:
    store = tmp_path / "store"
    src = tiny(tmp_path)
    pipeline.run_ingest(src, store)
    src.write_text(TINY.format(schema="IFC4").replace("'Tiny'", "'Renamed'"))
    pipeline.run_ingest(src, store)
    dump = "\n".join(_dump(store))
    assert '"Renamed"' in dump and '"Tiny"' not in dump


@pytest.mark.parametrize("failure", ["bad_file", "map_builder", "bulk_load"])
def test_failed_ingest_leaves_store_unchanged(
    tmp_path: Path, fake_map: None, monkeypatch: pytest.MonkeyPatch, failure: str
) -> None:
    store = tmp_path / "store"
    pipeline.run_ingest(tiny(tmp_path), store)
    before = _dump(store)
    other = tiny(tmp_path, "other")
    if failure == "bad_file":
        other.write_bytes(other.read_bytes()[:200])
    elif failure == "map_builder":

        def boom(model, model_id, progress=None):
            raise RuntimeError("map builder failed mid-way")

        monkeypatch.setattr(pipeline, "robot_map", boom)
    else:
        real = store_commit.commit_embedded

        class FailingStore:
            """Delegates to the real store; its second bulk_load fails (a disk error, say)."""

            def __init__(self, st: ox.Store) -> None:
                self.st, self.loads = st, 0

            def bulk_load(self, *a, **k) -> None:
                self.loads += 1
                if self.loads == 2:
                    raise OSError("disk full")
                self.st.bulk_load(*a, **k)

            def __getattr__(self, name: str):
                return getattr(self.st, name)

        def commit(st, *a):
            return real(FailingStore(st), *a)

        monkeypatch.setattr(store_commit, "commit_embedded", commit)
    with pytest.raises((BimlocError, RuntimeError, OSError)):
        pipeline.run_ingest(other, store)
    assert _dump(store) == before


def test_ingest_real_model_end_to_end(tmp_path: Path) -> None:
    """The real robot map builder (if present) on the smallest real model, via the CLI."""
    src = shared("ifc/wall_door_columnt_rgb4x3.ifc")
    r = subprocess.run(
        [str(BIMLOC), "ingest", str(src), "--store", str(tmp_path / "s")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "ifcowl graph" in r.stdout and "Traceback" not in r.stderr
    r = subprocess.run(
        [str(BIMLOC), "models", "--store", str(tmp_path / "s")], capture_output=True, text=True
    )
    assert r.returncode == 0 and "wall_door_columnt_rgb4x3" in r.stdout and "IFC4X3_ADD2" in r.stdout


def test_ifcowl_command(tmp_path: Path) -> None:
    out = tmp_path / "o.nt"
    r = subprocess.run(
        [str(BIMLOC), "ifcowl", str(tiny(tmp_path)), "-o", str(out), "--base", "http://example.org/i/"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert f"<http://example.org/i/IfcSIUnit_3> <{ontology.RDF}type> <{ontology.IFC4}IfcSIUnit> ." in text
    assert (
        f"<http://example.org/i/IfcSIUnit_3> <{ontology.IFC4}prefix_IfcSIUnit> <{ontology.IFC4}MILLI> ."
        in text
    )
    assert '"1.E-05"' in text  # the file's own spelling of the REAL
