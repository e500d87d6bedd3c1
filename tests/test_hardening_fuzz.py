"""Fuzz the IFC reader boundary: mutations of a small valid IFC (byte flips, truncations, junk
lines, broken references) give a model or a BimlocError, never another exception, never a crash.

Parsing runs in one worker process, so a crash of ifcopenshell (none seen in 500+ mutants tried
while writing this) fails the test with the input saved instead of killing pytest. Inputs that
parse are ingested for real (ifcOWL, robot map, store) in the worker too."""

from __future__ import annotations

import multiprocessing
import re
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import pytest
from hardening_util import EXAMPLE_IFC, ingest_in_worker, one_line_error, run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

GOOD = EXAMPLE_IFC.read_bytes()
LINES = GOOD.split(b"\n")
REFS = [m.start() for m in re.finditer(rb"#\d+", GOOD)]


Recipe = tuple  # (kind, parameters): small, so a failing example reads well


def apply(recipe: Recipe) -> bytes:
    kind, arg = recipe
    data = bytearray(GOOD)
    if kind == "flip":
        for i, b in arg:
            data[i] = b
    elif kind == "truncate":  # cut anywhere, with or without the trailer put back
        cut, trailer = arg
        data = data[:cut] + (b"\nENDSEC;\nEND-ISO-10303-21;\n" if trailer else b"")
    elif kind == "junk":
        at, junk = arg
        data = bytearray(b"\n".join([*LINES[:at], junk, *LINES[at:]]))
    elif kind == "string":  # a value changed inside a string: the model stays valid
        start, text = arg
        i = GOOD.index(b"'", start) + 1
        data[i : i + 1] = text
    else:  # references pointed elsewhere: at nothing, or at an entity of another type
        for pos, digit in arg:
            data[REFS[pos] + 1 : REFS[pos] + 2] = digit
    return bytes(data)


recipes = st.one_of(
    st.tuples(
        st.just("flip"),
        st.lists(st.tuples(st.integers(0, len(GOOD) - 1), st.integers(0, 255)), min_size=1, max_size=20),
    ),
    st.tuples(st.just("truncate"), st.tuples(st.integers(0, len(GOOD)), st.booleans())),
    st.tuples(st.just("junk"), st.tuples(st.integers(0, len(LINES)), st.binary(min_size=1, max_size=60))),
    st.tuples(
        st.just("string"),
        st.tuples(st.integers(0, len(GOOD) // 2), st.sampled_from([b"x", b"#1", b"\\X\\E9", b"\xc3\xa9"])),
    ),
    st.tuples(
        st.just("ref"),
        st.lists(
            st.tuples(st.integers(0, len(REFS) - 1), st.sampled_from([b"9", b"1", b"99"])),
            min_size=1,
            max_size=5,
        ),
    ),
)


def _pool() -> ProcessPoolExecutor:
    # spawn, not fork: a forked child inherits the locks of this process's store threads
    return ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))


@pytest.fixture(scope="module")
def worker():
    pool = [_pool()]
    yield pool
    pool[0].shutdown(cancel_futures=True)


SEEN: dict[str, int] = {}


@settings(max_examples=100, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])  # fmt: skip
@given(recipe=recipes)
def test_mutated_ifc_gives_a_model_or_a_bimloc_error(worker, tmp_path_factory, recipe):
    path = tmp_path_factory.mktemp("fuzz") / "mutant.ifc"
    path.write_bytes(apply(recipe))
    try:
        outcome = worker[0].submit(ingest_in_worker, str(path)).result(timeout=120)
    except BrokenProcessPool:
        worker[0] = _pool()
        pytest.fail(f"the IFC parser crashed the process on {path} (kept)")
    SEEN[outcome.split(":")[0]] = SEEN.get(outcome.split(":")[0], 0) + 1
    assert not outcome.startswith("OTHER"), f"{outcome} on {path} (kept)"


def test_fuzz_reached_both_outcomes():
    """The fuzz above is only worth something if it produced both models and errors."""
    if not SEEN:
        pytest.skip("run together with the fuzz test")
    assert SEEN.get("model", 0) > 0 and SEEN.get("error", 0) > 0, SEEN
    print("fuzz outcomes:", SEEN)


def test_broken_reference_is_one_line_through_the_cli(tmp_path):
    bad = tmp_path / "dangling.ifc"
    bad.write_bytes(
        GOOD.replace(b"DATA;", b"DATA;\n#999990=IFCWALL('0abcdefghijklmnopqrstu',#999999,$,$,$,$,$,$,$);", 1)
    )
    p = run("ingest", str(bad), "--store", str(tmp_path / "store"))
    assert "reference" in one_line_error(p) and p.returncode == 2


def test_reference_to_the_wrong_entity_type_is_one_line_through_the_cli(tmp_path):
    """Found by the fuzz: an Axis curve pointing at a direction crashed the robot map."""
    assert b"#53=IFCINDEXEDPOLYCURVE(#52," in GOOD
    bad = tmp_path / "wrong-type.ifc"
    bad.write_bytes(GOOD.replace(b"#53=IFCINDEXEDPOLYCURVE(#52,", b"#53=IFCINDEXEDPOLYCURVE(#44,", 1))
    p = run("ingest", str(bad), "--store", str(tmp_path / "store"))
    assert "inconsistent IFC model" in one_line_error(p) and p.returncode == 2
