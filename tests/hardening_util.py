"""Helpers shared by the hardening tests: the CLI as a subprocess, free ports, a served store."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_IFC = REPO / "examples" / "building.ifc"
BIMLOC = [sys.executable, "-m", "bimloc"]
SHORT_SCENARIO = "seed = 3\n[trajectory]\nlength = 12.0\n[world]\npeople = 0\nclutter = 0\n"


def run(*args: str, env: dict[str, str] | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*BIMLOC, *args], capture_output=True, text=True, timeout=timeout, env={**os.environ, **(env or {})}
    )


def one_line_error(p: subprocess.CompletedProcess) -> str:
    """Assert the CLI failed the way users are promised: non-zero, one error line, no traceback."""
    assert p.returncode != 0, p.stdout + p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    errors = [line for line in p.stderr.splitlines() if line.startswith("bimloc: error:")]
    assert len(errors) == 1, p.stderr
    return errors[0]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def served_process(store: Path, token: str) -> Iterator[tuple[str, subprocess.Popen]]:
    """``bimloc serve`` on ``store`` (a free port, an update token); yields the /sparql URL and
    the process (a test may kill it; it is stopped at the end if still running)."""
    port = free_port()
    proc = subprocess.Popen(
        [*BIMLOC, "serve", "--store", str(store), "--port", str(port)],
        env={**os.environ, "BIMLOC_UPDATE_TOKEN": token},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    url = f"http://127.0.0.1:{port}/sparql"
    try:
        wait_for_serve(proc, url, 60, lambda: proc.stdout.read() if proc.stdout else "serve exited")
        yield url, proc
    finally:
        if proc.poll() is None:
            stop_serve(proc)


@contextmanager
def served(store: Path, token: str) -> Iterator[str]:
    """``bimloc serve`` on ``store``; yields the /sparql URL."""
    with served_process(store, token) as (url, _):
        yield url


def wait_for_serve(proc: subprocess.Popen, sparql_url: str, seconds: float, log: Callable[[], str]) -> None:
    """Wait until ``bimloc serve`` answers ``ASK {}``; fail with its log if it exits first."""
    deadline = time.monotonic() + seconds
    while True:
        assert proc.poll() is None, log()
        try:
            if httpx.get(sparql_url, params={"query": "ASK {}"}, timeout=5).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        assert time.monotonic() < deadline, f"bimloc serve did not answer within {seconds:g} s"
        time.sleep(0.2)


def stop_serve(proc: subprocess.Popen) -> None:
    """Stop ``bimloc serve`` as Ctrl-C does; kill it if it has not stopped within 20 s."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="session")
def example_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, tuple[str, str, str]]:
    """(store with the example building, short simulated bag, initial pose "x y yaw") made once;
    tests copy the store (``shutil.copytree``) before writing to it."""
    d = tmp_path_factory.mktemp("hardening")
    store, bag, cfg = d / "store", d / "short.bag", d / "short.toml"
    p = run("ingest", str(EXAMPLE_IFC), "--store", str(store))
    assert p.returncode == 0, p.stderr
    cfg.write_text(SHORT_SCENARIO)
    truth = d / "truth.tum"
    p = run("simulate", "--store", str(store), "--storey", "Level 0", "--config", str(cfg),
            "--out", str(bag), "--truth", str(truth))  # fmt: skip
    assert p.returncode == 0, p.stderr
    first = next(line for line in truth.read_text().splitlines() if not line.startswith("#")).split()
    qz, qw = float(first[6]), float(first[7])
    yaw = 2 * math.atan2(qz, qw)
    return store, bag, (first[1], first[2], f"{yaw:.6f}")


def ingest_in_worker(path: str) -> str:
    """'model' | 'error' | 'OTHER <type>: <message>' (the fuzz test's worker process)."""
    from bimloc.core.errors import BimlocError
    from bimloc.ingest.pipeline import run_ingest

    try:
        with tempfile.TemporaryDirectory() as d:
            run_ingest(Path(path), Path(d) / "store")
        return "model"
    except BimlocError:
        return "error"
    except Exception as exc:
        return f"OTHER {type(exc).__name__}: {exc}"
