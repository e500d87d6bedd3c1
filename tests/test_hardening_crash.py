"""SIGKILL the writer mid-ingest and mid-replay, reopen the store, and find it consistent:
a model is fully there (catalog entry, same triple counts as a clean ingest) or absent (no graph
of it left); a run is complete or marked incomplete, and no association is half written."""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pyoxigraph as ox
from hardening_util import BIMLOC, EXAMPLE_IFC, run

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.ingest.catalog import list_models
from bimloc.localizer.explain import explain
from bimloc.query.store import EmbeddedStore

pytest_plugins = ("hardening_util",)  # the example_run fixture
RNG = random.Random(20261212)


def _sizes(path: Path) -> tuple[dict[str, int], list]:
    st = EmbeddedStore(path)
    try:
        sizes: dict[str, int] = {}
        for q in st.quads():
            if isinstance(q.graph_name, ox.NamedNode):
                sizes[q.graph_name.value] = sizes.get(q.graph_name.value, 0) + 1
        return sizes, list_models(st)
    finally:
        st.close()


def _kill_when(proc: subprocess.Popen, ready, delay: float, limit: float = 120) -> tuple[bool, float]:
    """SIGKILL ``proc`` ``delay`` s after ``ready()`` holds; (killed, seconds from ready to the
    end), killed False if it finished first."""
    deadline = time.monotonic() + limit
    while not ready() and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.005)
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < delay:
        time.sleep(0.005)
    if proc.poll() is not None:
        return False, time.monotonic() - t0
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    return True, time.monotonic() - t0


def _ingest_crash(ifc: Path, tmp: Path, fractions: list[float]) -> list[str]:
    """A clean ingest first (the reference and the length of its write), then kills at
    ``fractions`` of that write (which starts when ingest creates the store directory)."""
    outcomes: list[str] = []
    want: dict[str, int] = {}
    window = 0.0
    for i, frac in enumerate([None, *fractions]):
        store = tmp / f"crash{i}"
        proc = subprocess.Popen([*BIMLOC, "ingest", str(ifc), "--store", str(store)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        killed, took = _kill_when(proc, store.exists, 1e9 if frac is None else frac * window)
        sizes, models = _sizes(store)
        if frac is None:
            assert proc.returncode == 0 and models
            want, window = sizes, took
            continue
        if models:
            assert sizes == want, f"at {frac:.2f} of the write: listed model differs from a clean ingest"
            outcomes.append("complete" if killed else "finished")
        else:
            assert not sizes, f"at {frac:.2f} of the write: model absent but graphs left: {sorted(sizes)}"
            outcomes.append("absent")
    assert "absent" in outcomes or "complete" in outcomes, f"no kill landed: {outcomes}"
    return outcomes


def test_sigkill_mid_ingest_leaves_the_model_whole_or_absent(tmp_path):
    fractions = [0.05, *sorted(RNG.uniform(0.2, 0.95) for _ in range(2))]
    outcomes = _ingest_crash(EXAMPLE_IFC, tmp_path, fractions)
    print("ingest kill outcomes:", dict(zip(fractions, outcomes, strict=True)))


def test_sigkill_mid_real_ingest(tmp_path):
    from conftest import shared

    outcomes = _ingest_crash(shared("ifc/AC20-FZK-Haus.ifc"), tmp_path, [RNG.uniform(0.2, 0.8)])
    print("FZK-Haus kill outcomes:", outcomes)


ASSOC_PROPS = ("ofFeature", "scanIndex", "poseX", "poseY", "poseYaw", "residual", "inlier", "globalId")


def _replay_outcome(store: Path, rid: str, killed: bool) -> str:
    """The run as a reopened store holds it: absent, complete or incomplete (asserting that no
    association is half written and that a run that ended by itself is complete)."""
    st = EmbeddedStore(store)
    try:
        try:
            report = explain(st, rid)
        except BimlocError as exc:  # killed before the run's first transaction
            assert "no localization run" in str(exc)
            return "absent"
        g = ox.NamedNode(ontology.run_graph(rid))
        # pose estimates share some properties (scanIndex, poseX, ...): count associations' own
        assoc = {q.subject for q in st.quads(None, None, ox.NamedNode(ontology.ASSOCIATION), g)}
        counts = {
            p: sum(1 for q in st.quads(None, ox.NamedNode(ontology.BLC + p), None, g) if q.subject in assoc)
            for p in ASSOC_PROPS
        }
        nodes = len(assoc)
    finally:
        st.close()
    assert set(counts.values()) == {nodes}, f"half-written associations: {counts} vs {nodes}"
    # A kill may land after the run's commit marker (while the process closes the store):
    # then the run is complete. What must never happen is a run that ended but is not.
    assert report["complete"] or killed
    if not report["complete"]:
        p = run("explain", "--store", str(store), "--run", rid)
        assert p.returncode == 0 and "INCOMPLETE" in p.stdout, p.stdout + p.stderr
    return "complete" if report["complete"] else "incomplete"


def test_sigkill_mid_replay_leaves_runs_complete_or_marked(example_run, tmp_path):
    store_dir, bag, pose = example_run
    store = tmp_path / "store"
    shutil.copytree(store_dir, store)
    seen = []

    def replay(rid: str, delay: float) -> tuple[bool, float]:
        proc = subprocess.Popen(
            [*BIMLOC, "localize", str(bag), "--store", str(store), "--storey", "Level 0",
             "--initial-pose", *pose, "--run-id", rid],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ,
        )  # fmt: skip
        killed, took = _kill_when(proc, lambda: True, delay)
        if not killed:
            assert proc.returncode == 0
        return killed, took

    # a clean run first: how long a replay takes here, to kill the others within it
    _, whole = replay("killed0", 1e9)
    seen.append(_replay_outcome(store, "killed0", False))
    for i, frac in enumerate([RNG.uniform(0.45, 0.6), RNG.uniform(0.8, 0.95)], start=1):
        # On a shared machine a replay's length varies by more than the kill window (the first
        # run also pays the cold start): a replay that finished before its kill is checked like
        # any other, and the kill is tried again within the length that replay took.
        for attempt in range(3):
            rid = f"killed{i}.{attempt}"
            killed, took = replay(rid, frac * whole)
            seen.append(_replay_outcome(store, rid, killed))
            if killed:
                break
            whole = took
    assert "incomplete" in seen or "absent" in seen, f"no kill landed: {seen}"
    print("replay kill outcomes:", seen)
