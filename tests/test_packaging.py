"""The wheel: built without a setuptools warning, and holding every data file the package reads
(example queries, the browser view, vendored YASGUI, the ontology), at the path it reads it from.

The folders are mapped into ``bimloc`` by ``[tool.setuptools] package-dir``, so a data folder
missing from ``packages`` would be warned about and, in a future setuptools, dropped.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# source folder -> its package folder inside the wheel
FOLDERS = {
    "bimloc": "bimloc",
    "core": "bimloc/core",
    "examples": "bimloc/examples",
    "ontology": "bimloc/ontology",
    "ingest": "bimloc/ingest",
    "query": "bimloc/query",
    "localizer": "bimloc/localizer",
    "sim": "bimloc/sim",
    "mapping": "bimloc/mapping",
}
DATA = ("examples", "query/web", "ontology")


def _source_files(folder: Path) -> list[Path]:
    return [
        p for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
    ]


def test_the_wheel_is_built_quietly_and_ships_its_data(tmp_path: Path) -> None:
    src = tmp_path / "src"  # a copy, so the build's build/ and egg-info stay out of the tree
    for name in [*FOLDERS, "pyproject.toml", "README.md"]:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(path, src / name)
    p = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-v", "-w", str(tmp_path / "dist"), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if p.returncode and "Could not find a version that satisfies" in p.stdout + p.stderr:
        pytest.skip("pip could not fetch setuptools to build the wheel (no package index reachable)")
    assert p.returncode == 0, p.stderr[-2000:]
    out = p.stdout + p.stderr
    assert "BuildBackendWarning: Package" not in out, [
        line for line in out.splitlines() if "BuildBackendWarning" in line
    ]
    [wheel] = (tmp_path / "dist").glob("bimloc-*.whl")
    shipped = set(zipfile.ZipFile(wheel).namelist())
    for data in DATA:
        top = data.partition("/")[0]
        for f in _source_files(REPO / data):
            inside = f"{FOLDERS[top]}/{f.relative_to(REPO / top).as_posix()}"
            assert inside in shipped, f"{f.relative_to(REPO)} is not in the wheel (as {inside})"
