"""Hostile input through the CLI: each gives one error line and a non-zero exit (or is handled
on purpose), never a traceback; values that reach SPARQL stay values."""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hardening_util import EXAMPLE_IFC, one_line_error, run

from bimloc.query.store import EmbeddedStore

pytest_plugins = ("hardening_util",)  # the example_run fixture
SCANS = 240  # scans kept from the short bag: 6 s of data is enough to exercise the replay


def _rewrite(
    src: Path, dst: Path, scan: Callable[[int, object], object | None], extra_scan_type: bool = False
) -> Path:
    """Copy a ROS1 bag, passing each of the first SCANS scans through ``scan(i, msg)`` (None
    drops it; the bag time follows the header stamp); later scans are dropped."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from bimloc.sim.bag import typestore

    ts = typestore("ros1")
    with AnyReader([src], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as r, Writer(dst) as w:
        conns = {
            c.id: w.add_connection(c.topic, c.msgtype, typestore=ts, callerid="/x") for c in r.connections
        }
        if extra_scan_type:  # a second publisher on /scan with a type the replay does not read
            odd = w.add_connection("/scan", "std_msgs/msg/String", typestore=ts, callerid="/odd")
        n = 0
        for c, t, raw in r.messages():
            if c.topic == "/scan":
                if n >= SCANS:
                    continue
                msg = scan(n, r.deserialize(raw, c.msgtype))
                n += 1
                if msg is None:
                    continue
                st = msg.header.stamp
                t = max(t, st.sec * 10**9 + st.nanosec) if n > 1 else t
                raw = ts.serialize_ros1(msg, c.msgtype)
                if extra_scan_type and n % 10 == 0:
                    s = ts.types["std_msgs/msg/String"](data="hello")
                    w.write(odd, t, ts.serialize_ros1(s, "std_msgs/msg/String"))
            w.write(conns[c.id], t, raw)
    return dst


def _stamp(msg, t: float):
    Time = type(msg.header.stamp)  # noqa: N806 (a message class)
    sec = int(np.floor(t))
    header = dataclasses.replace(msg.header, stamp=Time(sec=sec, nanosec=round((t - sec) * 1e9) % 10**9))
    return dataclasses.replace(msg, header=header)


def _t(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _localize(example_run, tmp_path: Path, bag: Path, *extra: str):
    store_dir, _, pose = example_run
    store = tmp_path / "store"
    if not store.exists():
        shutil.copytree(store_dir, store)
    return run(
        "localize", str(bag), "--store", str(store), "--storey", "Level 0", "--initial-pose", *pose, *extra
    )


def _handled(p) -> None:
    """Either it localized, or it said why in one line: never a traceback."""
    assert "Traceback" not in p.stderr, p.stderr[-2000:]
    if p.returncode != 0:
        one_line_error(p)


BAD_BAGS: dict[str, tuple[Callable, bool]] = {
    "unknown-type-on-scan-topic": (lambda i, m: m, True),
    # every 7th scan swapped with its predecessor's stamp, every 11th repeating it
    "out-of-order-and-duplicate": (
        lambda i, m: _stamp(m, _t(m) - (0.05 if i % 7 == 3 else 0.025 if i % 11 == 5 else 0)),
        False,
    ),
    "time-jump": (lambda i, m: _stamp(m, _t(m) + (3600.0 if i >= SCANS // 2 else 0.0)), False),
    "all-ranges-invalid": (
        lambda i, m: dataclasses.replace(m, ranges=np.full(len(m.ranges), np.nan, dtype=np.float32)),
        False,
    ),
}


@pytest.mark.parametrize("case", list(BAD_BAGS))
def test_bad_bags_are_handled(example_run, tmp_path, case):
    scan, extra = BAD_BAGS[case]
    bag = _rewrite(example_run[1], tmp_path / f"{case}.bag", scan, extra)
    p = _localize(example_run, tmp_path, bag)
    _handled(p)
    print(
        case, "->", p.returncode, (p.stderr.strip().splitlines() or [""])[-1][:200], p.stdout.strip()[-200:]
    )


def test_malformed_step_is_one_line(tmp_path):
    good = EXAMPLE_IFC.read_bytes()
    cases = {
        "empty.ifc": b"",
        "html.ifc": b"<html><body>not a model</body></html>\n",
        "truncated.ifc": good[: len(good) // 2],
        "junk-data.ifc": good.replace(
            b"DATA;", b"DATA;\n#1=IFCWALL('x',#999999,$,,,,);\n#2= garbage ((;\n", 1
        ),
        "bad-schema.ifc": good.replace(b"IFC4", b"IFC9", 1),
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        p = run("ingest", str(tmp_path / name), "--store", str(tmp_path / "store"))
        line = one_line_error(p)
        assert name in line, line
    assert not (tmp_path / "store").exists() or not EmbeddedStore(tmp_path / "store").ask("ASK { ?s ?p ?o }")


def test_ifc_without_storeys_is_handled(tmp_path):
    from conftest import shared

    ifc = shared("ifc/structural_basic_sample_project.ifc")
    p = run("ingest", str(ifc), "--store", str(tmp_path / "store"))
    assert p.returncode == 0, p.stderr
    p = run("query", "--store", str(tmp_path / "store"), "-f", "json", "-e",
            "SELECT ?s WHERE { ?s <https://w3id.org/bimloc#syntheticStoreyFor> ?c }")  # fmt: skip
    assert p.returncode == 0 and "SyntheticStorey" in p.stdout, p.stdout + p.stderr


INJECT = [
    'Level 0" } } ; DROP ALL ; #',
    "x> } DELETE WHERE { ?s ?p ?o } #",
    "IfcWall' ) } UNION { ?s ?p ?o } #",
    "lidar2d> . ?s ?p ?o } ; CLEAR ALL #",
]


def _count(store: Path) -> int:
    st = EmbeddedStore(store)
    try:
        return int(st.select("SELECT (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } }")[0]["n"].value)
    finally:
        st.close()


def test_sparql_injection_through_cli_values_is_inert(example_run, tmp_path):
    """In-process (CliRunner: 40 commands); a BimlocError is the one-line error ``main`` prints."""
    from typer.testing import CliRunner

    from bimloc.cli import app
    from bimloc.core.errors import BimlocError

    store = tmp_path / "store"
    shutil.copytree(example_run[0], store)
    before = _count(store)
    s = str(store)
    runner = CliRunner()
    outcomes: dict[str, int] = {}
    for bad in INJECT:
        cmds = [
            ["near", "--store", s, "--storey", bad, "--pose", "1", "1", "0"],
            ["near", "--store", s, "--storey", "Level 0", "--pose", "1", "1", "0", "--sensor", bad],
            ["near", "--store", s, "--storey", "Level 0", "--pose", bad, "1", "0"],
            ["features", "list", "--store", s, "--class", bad],
            ["features", "disable", "--store", s, "--class", bad],
            ["features", "disable", "--store", s, "--sensor", bad, "--class", "IfcWall"],
            ["features", "enable", "--store", s, f"https://w3id.org/bimloc/{bad}"],
            ["features", "disable", "--store", s, bad],
            ["explain", "--store", s, "--run", bad],
            ["query", "--store", s, "--bind", f"x={bad}", "-e", "SELECT * WHERE { ?s ?p ?x }"],
        ]
        for cmd in cmds:
            r = runner.invoke(app, cmd)
            exc = r.exception
            ok = exc is None or isinstance(exc, BimlocError | SystemExit)
            assert ok, (cmd, "".join(__import__("traceback").format_exception(exc)))
            key = "error" if isinstance(exc, BimlocError) or r.exit_code else "ran"
            outcomes[key] = outcomes.get(key, 0) + 1
    assert _count(store) == before  # nothing dropped, added or switched
    st = EmbeddedStore(store)
    try:
        assert not st.ask("ASK { ?f <https://w3id.org/bimloc#disabled_for> ?s }")
    finally:
        st.close()
    print("injection outcomes:", outcomes)


def test_a_bag_with_two_scan_types_replays_with_a_warning(example_run, tmp_path):
    """Said once, also when the run is written out as a bag (which reuses the replay's reading)."""
    bag = _rewrite(example_run[1], tmp_path / "two-types.bag", lambda i, m: m, extra_scan_type=True)
    p = _localize(example_run, tmp_path, bag, "--out-bag", str(tmp_path / "run.mcap"))
    assert p.returncode == 0, p.stderr[-2000:]
    assert (tmp_path / "run.mcap").stat().st_size > 0
    warned = [line for line in p.stderr.splitlines() if "publishers" in line]
    assert len(warned) == 1, p.stderr
    assert warned[0].startswith(f"bimloc: warning: {bag}: topic /scan has 2 publishers")
    assert "std_msgs/msg/String" in warned[0]


def test_time_jumps_and_stamps_going_back_are_warned_and_the_run_goes_on(example_run, tmp_path):
    def odd(i: int, m):
        t = _t(m) + (3600.0 if i >= SCANS // 2 else 0.0)  # an hour's jump half-way
        return _stamp(m, t - (0.05 if i % 7 == 3 else 0.0))  # and some stamps going back

    p = _localize(example_run, tmp_path, _rewrite(example_run[1], tmp_path / "odd.bag", odd))
    assert p.returncode == 0, p.stderr[-2000:]
    warnings = [line for line in p.stderr.splitlines() if line.startswith("bimloc: warning:")]
    assert any("time jumps by 3600" in w for w in warnings), p.stderr
    assert any("stamp goes back or repeats" in w for w in warnings), p.stderr
    assert any("outside the odometry's span" in w for w in warnings), p.stderr
    assert "run " in p.stdout
