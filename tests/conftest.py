"""Shared test fixtures. Real data lives in ``../shared/data`` (read-only, never copied here);
tests that need it skip with a reason where it is absent."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_IFC = REPO / "examples" / "building.ifc"
SHARED_DATA = REPO.parent / "shared" / "data"
IFC_DIR = SHARED_DATA / "ifc"
REAL_MODELS = sorted(IFC_DIR.glob("*.ifc")) if IFC_DIR.is_dir() else []


def shared(rel: str) -> Path:
    """A path under ``../shared/data``, or skip the test saying what is missing."""
    p = SHARED_DATA / rel
    if not p.exists():
        pytest.skip(f"shared data not available: {p} (tests on real data need ../shared/data)")
    return p


def real_model_params() -> list:
    """pytest params over the ten real IFC models (one skipped param if they are absent)."""
    if not REAL_MODELS:
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"no real IFC models at {IFC_DIR}"))]
    return [pytest.param(p, id=p.stem) for p in REAL_MODELS]


@pytest.fixture(scope="session")
def fuseki():
    """A GeoSPARQL Fuseki 5.6.0 on 127.0.0.1 for the session (skips only without java/mvn)."""
    from bimloc.query.fuseki import Fuseki, missing_tools

    if missing_tools():
        pytest.skip(f"Fuseki needs {' and '.join(missing_tools())} on PATH")
    with Fuseki() as server:
        yield server


@pytest.fixture(scope="session")
def example_store_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example building ingested once per session: a closed store directory. Tests that
    write to it, or keep it open, take their own copy (:func:`copy_example`)."""
    from bimloc.ingest.pipeline import run_ingest

    d = tmp_path_factory.mktemp("example") / "store"
    run_ingest(EXAMPLE_IFC, d)
    return d


def copy_example(source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy of the ingested example store (pyoxigraph locks a store per open)."""
    return Path(shutil.copytree(source, tmp_path_factory.mktemp("example-copy") / "store"))
