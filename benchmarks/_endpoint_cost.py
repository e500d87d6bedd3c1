"""What the endpoint's isolation costs per query: the same data served by this tree's
``bimloc serve`` and by the tree of an earlier commit (``before``: in-process queries behind the
hand-written lexer guard), in the same run, over HTTP from one client.

The earlier tree is extracted with ``git archive`` into a temporary directory and run with the
same interpreter and dependencies (``PYTHONPATH``, with the package directories linked the way
``pyproject.toml`` maps them). Figures: p50 wall time per request from the client, and the CPU
time the server's processes spent per request (user+sys of the whole process tree, /proc).
"""

from __future__ import annotations

import contextlib
import io
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
# pyproject's package-dir: the bimloc.X packages live in top-level folders.
SUBPACKAGES = ("core", "ontology", "ingest", "query", "localizer", "sim", "mapping")
SMALL_SELECT = "PREFIX bot: <https://w3id.org/bot#> SELECT ?s WHERE { ?s a bot:Storey } ORDER BY ?s"


def old_tree(rev: str, into: Path) -> Path:
    """The source tree at ``rev`` under ``into``, importable as ``bimloc`` via PYTHONPATH."""
    data = subprocess.run(["git", "-C", str(REPO), "archive", rev], capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    for sub in SUBPACKAGES:
        link = into / "bimloc" / sub
        if (into / sub).is_dir() and not link.exists():
            link.symlink_to(into / sub, target_is_directory=True)
    return into


def _cpu(pid: int) -> float:
    """User+system seconds of ``pid`` and its descendants."""
    kids: dict[int, list[int]] = {}
    stats: dict[int, list[str]] = {}
    for e in os.listdir("/proc"):
        if e.isdigit():
            try:
                f = Path(f"/proc/{e}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            stats[int(e)] = f
            kids.setdefault(int(f[1]), []).append(int(e))
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        if p in stats:
            total += int(stats[p][11]) + int(stats[p][12])
        todo.extend(kids.get(p, []))
    return total / os.sysconf("SC_CLK_TCK")


@contextlib.contextmanager
def served(store_dir: Path, pythonpath: Path | None) -> Iterator[tuple[str, int]]:
    """``python -m bimloc serve`` (this tree, or the one on ``pythonpath``); (base URL, pid)."""
    from _serve import free_port

    port = free_port()
    env = {**os.environ, "BIMLOC_UPDATE_TOKEN": ""}
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    proc = subprocess.Popen(
        [sys.executable, "-m", "bimloc", "serve", "--store", str(store_dir), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
        cwd=str(pythonpath or REPO),
    )
    base = f"http://127.0.0.1:{port}"
    try:
        t0 = time.monotonic()
        while True:
            try:
                if httpx.get(f"{base}/sparql", params={"query": "ASK {}"}, timeout=5).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None or time.monotonic() - t0 > 120:
                err = proc.stderr.read().decode() if proc.stderr else ""
                raise RuntimeError(f"bimloc serve did not start: {err[-400:]}")
            time.sleep(0.2)
        yield base, proc.pid
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _measure(call: Callable[[int], None], pid: int, n: int) -> tuple[float, float]:
    """(p50 wall ms, server CPU ms per request) over ``n`` calls after two warm-ups."""
    call(-1)
    call(-2)
    walls = []
    c0 = _cpu(pid)
    for i in range(n):
        t = time.perf_counter()
        call(i)
        walls.append(time.perf_counter() - t)
    return statistics.median(walls) * 1e3, (_cpu(pid) - c0) / n * 1e3


def costs(
    store_dir: Path, poses: list[tuple[str, float, float]], radius: float, n: int, pythonpath: Path | None
) -> dict[str, tuple[float, float]]:
    """p50 and server CPU per request of the robot's ``/api/near``, a small SELECT (the same
    text each time, as robots and the page send), and a small SELECT whose text is new each
    time (nothing cached)."""
    with served(store_dir, pythonpath) as (base, pid), httpx.Client(timeout=60) as c:

        def ok(r: httpx.Response) -> None:
            if r.status_code != 200:
                raise RuntimeError(f"HTTP {r.status_code}: {r.text[:200]}")

        def robot(i: int) -> None:
            st, x, y = poses[i % len(poses)]
            ok(c.get(f"{base}/api/near", params={"storey": st, "x": x, "y": y, "radius": radius}))

        def select(_i: int) -> None:
            ok(c.get(f"{base}/sparql", params={"query": SMALL_SELECT}))

        def fresh(i: int) -> None:
            ok(c.get(f"{base}/sparql", params={"query": f"{SMALL_SELECT} LIMIT {i + 10}"}))

        return {
            "/api/near": _measure(robot, pid, n),
            "small SELECT (same text)": _measure(select, pid, n),
            "small SELECT (new text)": _measure(fresh, pid, n),
        }


def compare(
    store_dir: Path, poses: list[tuple[str, float, float]], radius: float, n: int, before: str
) -> None:
    """Print this tree's per-request cost beside ``before``'s, measured now on the same data."""
    with tempfile.TemporaryDirectory(prefix="bimloc-before-") as tmp:
        try:
            old = old_tree(before, Path(tmp))
        except subprocess.CalledProcessError as exc:
            print(f"  endpoint cost: cannot extract {before}: {exc.stderr.decode()[:200]}")
            return
        then = costs(store_dir, poses, radius, n, old)
        now = costs(store_dir, poses, radius, n, None)
    print(f"\n== endpoint cost per request, {n} requests each (before = {before}, in-process queries)")
    for k in now:
        (bw, bc), (aw, ac) = then[k], now[k]
        print(
            f"  {k:26s} p50 {bw:7.2f} -> {aw:7.2f} ms ({aw / bw:4.2f}x)   "
            f"server CPU {bc:7.2f} -> {ac:7.2f} ms/request"
        )
