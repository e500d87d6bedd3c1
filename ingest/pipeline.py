"""Ingesting an IFC model: the library entry point behind ``bimloc ingest``.

:func:`run_ingest` does all the work in memory first (open, ifcOWL, robot map) and touches the
store only at the end, in one :meth:`~bimloc.query.store.GraphStore.commit`, so a bad file or an
error mid-way leaves the store exactly as it was.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from bimloc import ontology
from bimloc.core.errors import BimlocError


@dataclass
class IngestResult:
    """What one ``bimloc ingest`` committed: the model id, its IFC schema, the triples per graph,
    the map builder's summary, and the time taken in all and per stage."""

    model_id: str
    schema: str
    triples: dict[str, int]  # graph IRI -> triples
    summary: dict = field(default_factory=dict)  # from the robot map builder
    seconds: float = 0.0
    path: str = ""  # how the store committed it: "bulk", "diff" or "remote"
    timings: dict[str, float] = field(default_factory=dict)  # stage -> seconds


Progress = Callable[[str, int, int], None]  # (stage, done, total)


def robot_map(model, model_id: str, progress: Callable[[int, int], None] | None = None):
    """The robot map of the model (a seam: tests put a fast stand-in here)."""
    from bimloc.ingest.robotmap import build_map
    from bimloc.ingest.robotmap.config import load_config

    return build_map(model, model_id, config=load_config(), progress=progress)


def run_ingest(
    source: Path,
    store_dir: str | Path,
    model_id: str | None = None,
    progress: Progress | None = None,
) -> IngestResult:
    """Convert ``source`` and commit it to the store at ``store_dir`` as model ``model_id``
    (default: the file name); ``progress(stage, done, total)`` hears about long stages."""
    from bimloc.ingest.catalog import entry, model_iri
    from bimloc.ingest.ifcowl import convert
    from bimloc.ingest.reader import open_ifc
    from bimloc.query.open import open_store

    t0 = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(stage: str, start: float) -> float:
        now = time.perf_counter()
        timings[stage] = now - start
        return now

    model = open_ifc(source)
    store = open_store(store_dir)  # before the work: a busy store is refused at once
    try:
        t = lap("open", t0)
        mid = ontology.slug(model_id or source.stem)
        stage = (
            (lambda name: lambda done, total: progress(name, done, total))
            if progress
            else (lambda name: None)
        )
        with _wrong_entity_types(source):
            graphs = {
                ontology.ifcowl_graph(mid): convert(
                    model, ontology.model_base(mid), source=source, progress=stage("ifcOWL")
                )
            }
            t = lap("ifcowl", t)
            result = robot_map(model, mid, stage("robot map"))
        t = lap("robot_map", t)
        graphs[ontology.map_graph(mid)] = result.ntriples
        counts = {g: data.count(b"\n") for g, data in graphs.items()}
        schema = model.schema_identifier if hasattr(model, "schema_identifier") else model.schema
        how = store.commit(model_iri(mid), graphs, entry(mid, source, schema, counts))
    finally:
        store.close()
    lap("store", t)
    return IngestResult(mid, schema, counts, dict(result.summary), time.perf_counter() - t0, how, timings)


@contextmanager
def _wrong_entity_types(source: Path):
    """A reference to an entity of the wrong type (``#12=IFCINDEXEDPOLYCURVE(#7,...)`` with #7 a
    direction) parses, and fails only where the attribute is read, as ifcopenshell's
    AttributeError "entity instance of type ... has no attribute": that is bad input."""
    try:
        yield
    except (AttributeError, TypeError) as exc:
        if "entity instance of type" not in str(exc):
            raise
        raise BimlocError(f"inconsistent IFC model: {exc}", source) from None
