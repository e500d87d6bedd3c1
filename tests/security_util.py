"""Helpers of the endpoint security tests: a live ``bimloc serve``, a loopback canary listener
that records every connection made to it, and the CPU time of a process tree."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pyoxigraph as ox
from hardening_util import free_port, stop_serve, wait_for_serve

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "examples" / "queries" / "sample-map.trig"
BIMLOC = [sys.executable, "-m", "bimloc"]
TOKEN = "sec-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
# 4,000 triples of one predicate: a join of them with themselves has 16 million rows.
RUNAWAY = "SELECT * WHERE { ?a <urn:sec:p> ?b . ?c <urn:sec:p> ?d } ORDER BY DESC(?b * ?d) ?a ?c"


def make_store(d: Path) -> Path:
    """The sample map plus 4,000 ``urn:sec:p`` triples (for runaway joins), on disk at ``d``."""
    s = ox.Store(str(d))
    s.load(path=str(SAMPLE), format=ox.RdfFormat.TRIG)
    p = ox.NamedNode("urn:sec:p")
    g = ox.NamedNode("urn:sec:big")
    s.extend(ox.Quad(ox.NamedNode(f"urn:sec:s{i}"), p, ox.Literal(i), g) for i in range(4000))
    s.flush()
    del s
    return d


@dataclass
class Live:
    base: str
    proc: subprocess.Popen
    store: Path
    log: Path

    @property
    def sparql(self) -> str:
        return f"{self.base}/sparql"


@contextmanager
def serving(store: Path, config: str = "") -> Iterator[Live]:
    """``bimloc serve`` on ``store`` with a token and a ``[serve]`` table; waits until it answers."""
    port = free_port()
    cfg = store.parent / f"serve-{port}.toml"
    cfg.write_text(f"[serve]\n{config}\n")
    log = store.parent / f"serve-{port}.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [*BIMLOC, "serve", "--store", str(store), "--port", str(port), "--config", str(cfg)],
            env={**os.environ, "BIMLOC_UPDATE_TOKEN": TOKEN},
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    base = f"http://127.0.0.1:{port}"
    try:
        wait_for_serve(proc, f"{base}/sparql", 90, log.read_text)
        yield Live(base, proc, store, log)
    finally:
        stop_serve(proc)


@dataclass
class Canary:
    """A TCP listener on loopback; ``hits`` gets the first bytes of every connection."""

    sock: socket.socket
    hits: list[bytes] = field(default_factory=list)

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/anything"

    def settle(self, seconds: float = 0.3) -> list[bytes]:
        """Wait a little for late connections, then return what arrived."""
        time.sleep(seconds)
        return list(self.hits)


@contextmanager
def canary() -> Iterator[Canary]:
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(16)
    sock.settimeout(0.1)
    c = Canary(sock)
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                conn, _ = sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(0.5)
            try:
                c.hits.append(conn.recv(200) or b"<connected>")
            except OSError:
                c.hits.append(b"<connected>")
            conn.close()

    t = threading.Thread(target=accept, daemon=True)
    t.start()
    try:
        yield c
    finally:
        stop.set()
        t.join(2)
        sock.close()


def tree(pid: int) -> list[int]:
    """``pid`` and all its descendants (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, []))
    return out


def cpu_seconds(pid: int) -> float:
    """User+system CPU time of ``pid`` and its live descendants, in seconds."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for p in tree(pid):
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])  # utime, stime
    return total / tick


def seccomp_mode(pid: int) -> int:
    """The ``Seccomp:`` field of /proc/PID/status (2 = a filter is installed)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("Seccomp:"):
            return int(line.split()[1])
    return -1
