"""A fleet on one graph: N simulated robots on one ``bimloc serve`` (Office_A), loopback only.

    .venv/bin/python benchmarks/fleet.py [--robots 1,10,50,100] [--seconds 20] [--fuseki-robots 10]

Each robot is a thread (spread over ``--processes`` client processes) that replays the poses of
an own seeded drive of Office_A Level 1 at real speed (``out/drives``; a loop over the storey
if none is cached), each robot starting at another point of the drive. A robot reads its
storey's map once (:class:`bimloc.query.follow.LocalMap`) and follows the change feed; every
second it asks ``/api/near`` at its pose and writes a batch of 5 associations (75
quads, one idempotent ``/api/batch`` call). Meanwhile one client switches a wall face off
and on again every 2 s and another runs the BIM engineer's example queries (examples/queries)
one after another.

Printed per N: near-query and batch-write latency p50/p99 (ms), the delay from a switch to
the last robot that saw it (p50 and max over the switches, ms), CPU per robot (server and
client, % of one core), associations lost and duplicated, counted against what each robot
sent (stored association nodes per run graph; a node with two timestamps is a duplicate).
Then the same at ``--fuseki-robots`` on Apache Jena Fuseki (robots poll its change log's counter;
near() uses bimloc's client-side index; writes are conditional SPARQL updates).

The client threads share the 2 cores with the server, so wall-clock latencies include the
clients' own load; CPU is read from /proc for the server's process tree and the clients.
To tell the causes of a late switch apart, bimloc serve's events carry when the switch was
queued for the writer, started and committed, and when each feed's frame was made; printed
per N as the switch's path (request -> queued: the event loop reaching the request; queued
-> started: the writer queue; started -> commit: the switch itself; commit -> sent: the
event loop reaching the last feed; sent -> received: the slowest robot reading it), with
the server's event-loop thread's time on a CPU and runnable but waiting for one (/proc
schedstat). ``--server-nice`` sets the server's niceness apart from the benchmark's.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pyoxigraph as ox
import shapely

sys.path.insert(0, str(Path(__file__).parent))
from _ingest import ingest
from _serve import BIMLOC, free_port

from bimloc import ontology

REPO = Path(__file__).resolve().parents[1]
OFFICE_A = REPO.parent / "shared" / "data" / "ifc" / "Office_A_20110811.ifc"
DRIVES = REPO / "out" / "drives"
STOREY = "Level 1"
TOKEN = "fleet-bench"
XSD = ontology.XSD


# -- the robot's poses ----------------------------------------------------------------------
def drive_poses(storey_features: list) -> tuple[np.ndarray, np.ndarray]:
    """(t, [x, y]) of an own seeded Office_A Level 1 drive (its ground truth), else a loop
    through the middle of the storey at 0.5 m/s."""
    for d in sorted(DRIVES.glob("Office_A_20110811_Level_1-s*")):
        tum = d / "truth.tum"
        if tum.exists():
            rows = np.loadtxt(tum, comments="#", usecols=(0, 1, 2))
            return rows[:, 0] - rows[0, 0], rows[:, 1:3]
    xs = [f.geometry.centroid.x for f in storey_features]
    ys = [f.geometry.centroid.y for f in storey_features]
    cx, cy, r = float(np.median(xs)), float(np.median(ys)), 3.0
    t = np.arange(0, 2 * np.pi * r / 0.5, 0.1)
    return t, np.c_[cx + r * np.cos(t * 0.5 / r), cy + r * np.sin(t * 0.5 / r)]


def pose_at(t: np.ndarray, xy: np.ndarray, s: float) -> tuple[float, float]:
    s = s % t[-1]
    return float(np.interp(s, t, xy[:, 0])), float(np.interp(s, t, xy[:, 1]))


# -- one robot ------------------------------------------------------------------------------
def association_quads(run: str, graph: str, seq: int, feats: list, x: float, y: float) -> tuple[list, list]:
    """Quads of ``len(feats)`` associations in the shape the localizer writes, and their IRIs."""
    g, prov = ox.NamedNode(graph), ontology.PROV
    dbl, integer = ox.NamedNode(XSD + "double"), ox.NamedNode(XSD + "integer")
    now = ox.Literal(
        time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime()), datatype=ox.NamedNode(XSD + "dateTime")
    )
    quads, iris = [], []
    for i, f in enumerate(feats):
        a = ox.NamedNode(f"{run}/assoc/{seq}-{i}")
        d = float(f.geometry.distance(shapely.Point(x, y)))
        for p, o in (
            (ox.NamedNode(ontology.RDF + "type"), ox.NamedNode(ontology.ASSOCIATION)),
            (ox.NamedNode(ontology.RDF + "type"), ox.NamedNode(prov + "Entity")),
            (ox.NamedNode(prov + "wasGeneratedBy"), ox.NamedNode(run)),
            (ox.NamedNode(prov + "atTime"), now),
            (ox.NamedNode(ontology.SCAN_INDEX), ox.Literal(str(seq), datatype=integer)),
            (ox.NamedNode(ontology.POSE_X), ox.Literal(repr(x), datatype=dbl)),
            (ox.NamedNode(ontology.POSE_Y), ox.Literal(repr(y), datatype=dbl)),
            (ox.NamedNode(ontology.POSE_YAW), ox.Literal("0.0", datatype=dbl)),
            (ox.NamedNode(ontology.OF_FEATURE), ox.NamedNode(f.iri)),
            (ox.NamedNode(prov + "wasDerivedFrom"), ox.NamedNode(f.iri)),
            (ox.NamedNode(ontology.OF_ELEMENT), ox.NamedNode(f.element)),
            (ox.NamedNode(ontology.GLOBAL_ID), ox.Literal(f.global_id)),
            (
                ox.NamedNode(ontology.MEASUREMENT_KIND),
                ox.Literal("wall" if f.kind == "wall_face" else f.kind),
            ),
            (ox.NamedNode(ontology.MEASURED_DISTANCE), ox.Literal(repr(d), datatype=dbl)),
            (ox.NamedNode(ontology.RESIDUAL), ox.Literal("0.01", datatype=dbl)),
        ):
            quads.append(ox.Quad(a, p, o, g))
        iris.append(a.value)
    return quads, iris


@dataclass
class RobotStats:
    near_ms: list[float] = field(default_factory=list)
    write_ms: list[float] = field(default_factory=list)
    sent: dict[str, list[str]] = field(default_factory=dict)  # run graph -> association IRIs acknowledged
    failed_batches: int = 0
    errors: list[str] = field(default_factory=list)
    # toggle activity -> (receipt, monotonic s; receipt, wall s; the server's commit, wall s or None)
    seen: dict[str, list[tuple]] = field(default_factory=dict)
    retried: int = 0
    cpu_s: float = 0.0
    feed_errors: int = 0  # feed connections lost (or polls failed) and tried again
    seen_count: dict[int, int] = field(default_factory=dict)  # robot -> switches it saw


def robot(
    k: int,
    url: str,
    backend: str,
    storey: str,
    start: Any,
    seconds: float,
    shared: Any,
    out: RobotStats,
    lock: threading.Lock,
) -> None:
    from bimloc.query import map as qmap
    from bimloc.query.follow import follow

    store, client, (t, xy) = shared
    run = f"{ontology.BASE}run/fleet-{os.getpid()}-{k}"
    graph = ontology.run_graph(f"fleet-{os.getpid()}-{k}")

    def on_change(change: dict) -> None:
        if change.get("kind") == "toggle":
            with lock:
                stamps = tuple(change.get(key) for key in ("queued", "started", "sent"))
                got = (time.monotonic(), time.time(), change.get("time"), k, *stamps)
                out.seen.setdefault(change["activity"], []).append(got)

    time.sleep(0.05 * k)  # a fleet switched on over a few seconds, not at one instant
    for attempt in range(5):  # a robot that cannot read its map yet tries again
        try:
            local, follower = follow(store, storey, on_change=on_change)
            break
        except Exception as exc:
            with lock:
                out.errors.append(f"map read, attempt {attempt + 1}: {type(exc).__name__}")
            time.sleep(1.0)
    else:
        local = follower = None
    # the clock starts once every robot holds its map and follows the feed (a robot joining
    # after a switch reads a map that already has it, and would count it as missed)
    ready, clock, go, _switched = start
    if follower is not None:
        follower.connected.wait(120)
    with ready.get_lock():
        ready.value += 1
    go.wait(600)
    t0 = clock.value
    if local is None:
        return
    rng = random.Random(k)
    offset = rng.uniform(0, float(t[-1]))
    phase = rng.uniform(0, 1.0)
    seq, sent = 0, []
    while time.monotonic() < t0 + phase:
        time.sleep(0.01)
    nxt = t0 + phase
    while nxt < t0 + seconds:
        time.sleep(max(0.0, nxt - time.monotonic()))
        x, y = pose_at(t, xy, time.monotonic() - t0 + offset)
        try:
            s = time.perf_counter()
            if backend == "serve":
                r = client.get(f"{url.rsplit('/', 1)[0]}/api/near", params={"storey": storey, "x": x, "y": y})
                r.raise_for_status()
            else:
                qmap.near(store, storey, x, y)
            near_ms = (time.perf_counter() - s) * 1e3
            feats = local(x, y, 6.0)[:5]
            quads, iris = association_quads(run, graph, seq, feats, x, y)
            s = time.perf_counter()
            store.add_quads(quads, f"fleet-{os.getpid()}-{k}.{seq}")
            write_ms = (time.perf_counter() - s) * 1e3
            sent.extend(iris)
            with lock:
                out.near_ms.append(near_ms)
                out.write_ms.append(write_ms)
        except Exception as exc:  # a failed batch is known to its robot: counted, not lost
            with lock:
                out.failed_batches += 1
                out.errors.append(f"{type(exc).__name__}: {str(exc)[:120]}")
        seq += 1
        nxt += 1.0
    # the feed is followed until the switcher is done (on a loaded machine its switches run
    # late) and 3 s more, so every switch made is counted for every robot
    start[3].wait(seconds + 300)
    time.sleep(3.0)
    if follower is not None:
        follower.stop(0.2)
    with lock:
        out.sent[graph] = sent
        out.feed_errors += follower.errors if follower is not None else 0
        out.seen_count[k] = sum(1 for ts in out.seen.values() for g in ts if g[3] == k)


def robot_process(
    ids: list[int], url: str, backend: str, storey: str, start: Any, seconds: float, poses: Any, q: Any
) -> None:
    from bimloc.query.remote import RemoteStore

    cpu0 = time.process_time()
    store = RemoteStore(url, update_token=TOKEN, timeout_s=10.0)
    client = httpx.Client(timeout=30.0, limits=httpx.Limits(max_connections=len(ids) + 4))
    out, lock = RobotStats(), threading.Lock()
    threads = [
        threading.Thread(
            target=robot,
            args=(k, url, backend, storey, start, seconds, (store, client, poses), out, lock),
            daemon=True,
        )
        for k in ids
    ]
    for th in threads:
        th.start()
    for th in threads:
        th.join(seconds + 120)
    out.retried = store.retried
    out.cpu_s = time.process_time() - cpu0
    q.put(out)


# -- the server, the switcher, the BIM engineer -----------------------------------------------
def tree_cpu(pid: int) -> float:
    """CPU seconds (user + system) of ``pid`` and its descendants, from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    parents: dict[int, int] = {}
    times: dict[int, float] = {}
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                f = (p / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(p.name)] = int(f[1])
            times[int(p.name)] = (int(f[11]) + int(f[12])) / tick
    keep, frontier = {pid}, [pid]
    while frontier:
        cur = frontier.pop()
        for c, pp in parents.items():
            if pp == cur and c not in keep:
                keep.add(c)
                frontier.append(c)
    return sum(times.get(p, 0.0) for p in keep)


def sched(pid: int | None) -> tuple[float, float]:
    """(s on a CPU, s runnable but waiting for a CPU) of ``pid``'s main thread (the server's
    event loop), from /proc schedstat: what the machine's load costs it, apart from its work.
    NaN without a server process of ours (``None``) or once it is gone."""
    if pid is not None:
        try:
            run, wait = Path(f"/proc/{pid}/task/{pid}/schedstat").read_text().split()[:2]
            return int(run) / 1e9, int(wait) / 1e9
        except (OSError, ValueError):
            pass
    return float("nan"), float("nan")


def switcher(
    url: str, backend: str, storey: str, feats: list, t0: float, seconds: float, sent: dict, noops: list
) -> None:
    from bimloc.query import toggle
    from bimloc.query.remote import RemoteStore

    rng = random.Random(0)
    base = url.rsplit("/", 1)[0]
    store = RemoteStore(url, update_token=TOKEN)
    # one session, as a BIM engineer's tool keeps: a new client per switch would add its own
    # set-up (an SSL context, a connection) to every switch's delay
    client = httpx.Client(timeout=30, headers={"Authorization": f"Bearer {TOKEN}"})
    nxt = t0 + 2.0
    while nxt < t0 + seconds - 2.0:
        time.sleep(max(0.0, nxt - time.monotonic()))
        f = rng.choice(feats)
        for action in ("disable", "enable"):
            s, s_wall = time.monotonic(), time.time()
            if backend == "serve":
                r = client.post(f"{base}/api/features/{action}", json={"features": [f.iri]})
                act, changed = r.json()["activity"], r.json()["features"]
            else:
                t = toggle.switch(store, action, toggle.Selection(iris=(f.iri,)))
                act, changed = t.activity, t.features
            if changed:  # a switch that flipped nothing publishes no change
                sent[act] = (s, time.monotonic(), s_wall)
            else:
                noops.append(act)
            time.sleep(1.0)
        nxt += 2.0
    client.close()


def engineer(url: str, t0: float, seconds: float, out: list) -> None:
    queries = [p.read_text() for p in sorted((REPO / "examples" / "queries").glob("*.rq"))]
    query_url = url if url.endswith("/sparql") else f"{url}/query"
    with httpx.Client(timeout=60) as c:
        i = 0
        while time.monotonic() < t0 + seconds:
            s = time.perf_counter()
            r = c.post(
                query_url,
                data={"query": queries[i % len(queries)]},
                headers={"Accept": "application/sparql-results+json"},
            )
            out.append(((time.perf_counter() - s) * 1e3, r.status_code))
            i += 1
            time.sleep(0.5)


def check_stored(store: Any, sent: dict[str, list[str]]) -> tuple[int, int, int]:
    """(sent, lost, duplicated) associations: each run graph's association nodes against what
    its robot sent; a node with more than one timestamp was stored twice."""
    total = lost = dup = 0
    for graph, iris in sent.items():
        rows = store.select(
            f"SELECT ?a (COUNT(DISTINCT ?t) AS ?n) WHERE {{ GRAPH <{graph}> {{ ?a a <{ontology.ASSOCIATION}> ; <{ontology.PROV}atTime> ?t }} }} GROUP BY ?a"
        )
        stored = {r["a"].value: int(r["n"].value) for r in rows}
        total += len(iris)
        lost += sum(1 for a in iris if a not in stored)
        dup += sum(1 for a in iris if stored.get(a, 0) > 1) + sum(1 for a in stored if a not in set(iris))
    return total, lost, dup


def big_batches(store: Any, feats: list, sizes: tuple[int, ...] = (3_000, 9_000), repeat: int = 3) -> str:
    """Fuseki after the fleet run: the time of one atomic idempotent batch of each size (quads;
    a replay of a long drive writes thousands at once), and of its retry with the same id (the
    conditional update finds the id and inserts nothing)."""
    out = []
    graph = ontology.run_graph("fleet-big")
    for size in sizes:
        took, again = [], []
        for k in range(repeat):
            quads: list = []
            seq = 0
            while len(quads) < size:
                more, _ = association_quads(
                    f"{ontology.BASE}run/fleet-big", graph, seq, feats[seq % 700 :][:5], 0.0, 0.0
                )
                quads += more
                seq += 1
            bid = f"fleet-big-{size}-{k}-{os.getpid()}"
            s = time.perf_counter()
            store.add_quads(quads[:size], bid)
            took.append(time.perf_counter() - s)
            s = time.perf_counter()
            store.add_quads(quads[:size], bid)  # Fuseki's answer cannot say it was skipped
            again.append(time.perf_counter() - s)
        out.append(
            f"{size} quads: {1e3 * statistics.median(took):.0f} ms (retry {1e3 * statistics.median(again):.0f} ms)"
        )
    return "Fuseki, one batch (median of 3, idle): " + "; ".join(out)


def counted(r: dict, store: Any) -> None:
    """Fill in the run's sent / lost / duplicated associations, as ``store`` holds them."""
    r["sent"], r["lost"], r["dup"] = check_stored(store, r.pop("sent_iris"))


def pct(xs: list[float], p: float) -> float:
    return float(np.percentile(xs, p)) if xs else float("nan")


def fleet(
    url: str,
    backend: str,
    n: int,
    seconds: float,
    processes: int,
    storey: str,
    feats: list,
    poses: Any,
    server_pid: int | None,
) -> dict:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    # robots ready, t0, go, the switcher done
    start = (ctx.Value("i", 0), ctx.Value("d", 0.0), ctx.Event(), ctx.Event())
    groups = [list(range(i, n, processes)) for i in range(min(processes, n))]
    procs = [
        ctx.Process(target=robot_process, args=(g, url, backend, storey, start, seconds, poses, q))
        for g in groups
    ]
    for p in procs:
        p.start()
    deadline = time.monotonic() + 120.0 + 1.0 * n
    while start[0].value < n and time.monotonic() < deadline:
        time.sleep(0.1)
    t0 = time.monotonic() + 1.0
    start[1].value = t0
    start[2].set()
    sent_toggles: dict[str, float] = {}
    noops: list[str] = []
    queries: list = []
    helpers = [
        threading.Thread(
            target=switcher, args=(url, backend, storey, feats, t0, seconds, sent_toggles, noops)
        ),
        threading.Thread(target=engineer, args=(url, t0, seconds, queries)),
    ]
    time.sleep(max(0.0, t0 - time.monotonic()))
    cpu0 = tree_cpu(server_pid) if server_pid else None
    loop0 = sched(server_pid)
    w0 = time.monotonic()
    for h in helpers:
        h.start()
    helpers[0].join()
    start[3].set()
    results = [q.get(timeout=seconds + 300) for _ in procs]
    wall = time.monotonic() - w0
    server_cpu = tree_cpu(server_pid) - cpu0 if server_pid and cpu0 is not None else float("nan")
    loop1 = sched(server_pid)
    for h in helpers:
        h.join()
    for p in procs:
        p.join()
    near = [x for r in results for x in r.near_ms]
    write = [x for r in results for x in r.write_ms]
    sent = {g: iris for r in results for g, iris in r.sent.items()}
    seen: dict[str, list[tuple]] = {}
    for r in results:
        for act, ts in r.seen.items():
            seen.setdefault(act, []).extend(ts)
    # request: from sending the switch; commit: from the server's commit (bimloc serve stamps
    # its events) or, on Fuseki, from the update's answer (which comes after its commit)
    delays, commits, missed = [], [], 0
    path: dict[str, list[float]] = {k: [] for k in PATH}
    for act, (s, answered, s_wall) in sent_toggles.items():
        got = seen.get(act, [])
        missed += n - len(got)
        if got:
            delays.append((max(g[0] for g in got) - s) * 1e3)
            stamp = got[0][2] if isinstance(got[0][2], float) else None
            late = max(g[1] for g in got) - stamp if stamp else max(g[0] for g in got) - answered
            commits.append(late * 1e3)
            if stamp and got[0][4] is not None:  # bimloc serve's stamps of the switch's path
                queued, started = got[0][4], got[0][5]
                for key, ms in zip(
                    PATH,
                    (
                        queued - s_wall,
                        started - queued,
                        stamp - started,
                        max(g[6] for g in got) - stamp,
                        max(g[1] - g[6] for g in got),
                    ),
                    strict=True,
                ):
                    path[key].append(ms * 1e3)
            elif not stamp:  # Fuseki: the switch's own requests, then the robots' polls
                path.setdefault("request->answered", []).append((answered - s) * 1e3)
                path.setdefault("answered->last robot", []).append((max(g[0] for g in got) - answered) * 1e3)
    errors = [e for r in results for e in r.errors]
    return {
        "backend": backend,
        "n": n,
        "near_p50": pct(near, 50),
        "near_p99": pct(near, 99),
        "near_hz": len(near) / max(n * seconds, 1e-9),
        "write_p50": pct(write, 50),
        "write_p99": pct(write, 99),
        "toggles": len(sent_toggles),
        "toggle_p50": pct(delays, 50),
        "toggle_max": max(delays) if delays else float("nan"),
        "commit_p50": pct(commits, 50),
        "commit_max": max(commits) if commits else float("nan"),
        "missed": missed,
        "path": {key: (pct(ms, 50), max(ms) if ms else float("nan")) for key, ms in path.items()},
        "server_cpu_pct": 100 * server_cpu / wall / n,
        "server_cores": server_cpu / wall,
        # the event loop's thread: share of the wall on a CPU, and runnable but waiting for one
        "loop_run": (loop1[0] - loop0[0]) / wall,
        "loop_wait": (loop1[1] - loop0[1]) / wall,
        "client_cpu_pct": 100 * sum(r.cpu_s for r in results) / wall / n,
        "sent_iris": sent,
        "noop_switches": len(noops),
        "feed_errors": sum(r.feed_errors for r in results),
        "failed": sum(r.failed_batches for r in results),
        "retried": sum(r.retried for r in results),
        "bim_ms": statistics.median([q[0] for q in queries]) if queries else float("nan"),
        "bim_bad": sum(1 for q in queries if q[1] != 200),
        "errors": errors[:3],
        "short": {k: c for r in results for k, c in r.seen_count.items() if c < len(sent_toggles)},
    }


# a switch's path on bimloc serve, from the stamps its events carry (the last robot for the
# last two): request sent -> handler queued the write -> writer started it -> committed ->
# the event loop wrote the last feed's frame -> the slowest robot read its frame
PATH = ("request->queued", "queued->started", "started->commit", "commit->sent", "sent->received")


def path_line(r: dict) -> str:
    parts = [f"{key} {p50:.0f} / {mx:.0f}" for key, (p50, mx) in r["path"].items() if p50 == p50]
    cpu = f"  {r['backend']} {r['n']}: server process {r['server_cores']:.2f} cores"
    if r["backend"] == "serve":
        cpu += (
            f"; its event loop's thread on a CPU {100 * r['loop_run']:.0f} % and waiting for one "
            f"{100 * r['loop_wait']:.0f} % of the wall"
        )
    if not parts:
        return cpu
    return cpu + f"\n  {r['backend']} {r['n']}: switch path p50 / max ms: " + "; ".join(parts)


def serve_proc(store: Path, niceness: int | None = None) -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen(
        [str(BIMLOC), "serve", "--store", str(store), "--port", str(port)],
        env={**os.environ, "BIMLOC_UPDATE_TOKEN": TOKEN},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=None if niceness is None else lambda: os.setpriority(os.PRIO_PROCESS, 0, niceness),
    )
    url = f"http://127.0.0.1:{port}/sparql"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(
                f"bimloc serve exited: {proc.stderr.read().decode()[-500:] if proc.stderr else ''}"
            )
        try:
            if httpx.get(url, params={"query": "ASK {}"}, timeout=5).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        time.sleep(0.3)
    proc.kill()
    raise SystemExit("bimloc serve did not start within 120 s")


def row(r: dict) -> str:
    return (
        f"| {r['backend']} | {r['n']} | {r['near_p50']:.1f} / {r['near_p99']:.1f} | {r['near_hz']:.2f} | "
        f"{r['write_p50']:.1f} / {r['write_p99']:.1f} | {r['commit_p50']:.0f} / {r['commit_max']:.0f} | {r['toggle_p50']:.0f} / {r['toggle_max']:.0f} ({r['toggles']}, missed {r['missed']}, no-op {r['noop_switches']}) | "
        f"{r['server_cpu_pct']:.2f} / {r['client_cpu_pct']:.2f} | {r['sent']} | {r['lost']} / {r['dup']} | "
        f"{r['failed']} / {r['retried']} | {r['feed_errors']} | {r['bim_ms']:.0f} ({r['bim_bad']} bad) |"
    )


HEADER = (
    "| backend | robots | near p50 / p99 ms | near Hz per robot | batch write p50 / p99 ms | commit -> last robot p50 / max ms | switch request -> last robot p50 / max ms (switches) | "
    "CPU % of a core per robot: server / client | associations sent | lost / duplicated | failed batches / retried | feed reconnects | BIM query p50 ms |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", default="1,10,50,100")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--fuseki-robots", type=int, default=10, help="0: no Fuseki run")
    ap.add_argument(
        "--server-nice",
        type=int,
        default=None,
        help="niceness of bimloc serve (default: this process's); e.g. 0 beside a niced benchmark, "
        "to see the server with the CPU it asks for on a machine others load",
    )
    args = ap.parse_args()
    if not OFFICE_A.exists():
        raise SystemExit(f"{OFFICE_A} not found (the shared data)")
    from bimloc.query import map as qmap
    from bimloc.query.store import EmbeddedStore

    with tempfile.TemporaryDirectory(prefix="bimloc-fleet-") as tmp:
        pristine = REPO / "out" / "fleet" / "office-a-store"  # ingested once, reused by later runs
        if not (pristine / ".ingested").exists():
            shutil.rmtree(pristine, ignore_errors=True)
            t = time.perf_counter()
            err = ingest(OFFICE_A, pristine)
            if err:
                raise SystemExit(f"ingest failed: {err}")
            (pristine / ".ingested").write_text("")
            print(f"Office_A ingested in {time.perf_counter() - t:.0f} s (wall, shared machine)", flush=True)
        st = EmbeddedStore(pristine, read_only=True)
        storey = qmap.resolve_storey(st, STOREY)
        feats = [f for f in qmap.storey_features(st, storey) if f.perceivable and f.kind == "wall_face"]
        poses = drive_poses(feats)

        # Fuseki gets the robot map and the catalog (not the ifcOWL graph: its load alone takes
        # minutes here, and neither the robots nor the example queries read it)
        def for_fuseki(q: ox.Quad) -> bool:
            g = q.graph_name
            return isinstance(g, ox.NamedNode) and (
                g.value.endswith("/map") or g.value == ontology.CATALOG_GRAPH
            )

        nq = ox.serialize([q for q in st.quads() if for_fuseki(q)], format=ox.RdfFormat.N_QUADS)
        del st
        print(f"storey {STOREY}: {len(feats)} perceivable wall faces; drive of {poses[0][-1]:.0f} s; "
              f"{os.cpu_count()} cores shared with the other engineers' jobs (load {os.getloadavg()[0]:.1f})", flush=True)  # fmt: skip
        rows = []
        for n in [int(x) for x in args.robots.split(",") if x]:
            store = Path(tmp) / f"serve-{n}"
            shutil.copytree(pristine, store)
            proc, url = serve_proc(store, args.server_nice)
            try:
                rows.append(
                    fleet(url, "serve", n, args.seconds, args.processes, storey, feats, poses, proc.pid)
                )
            finally:
                proc.terminate()
                proc.wait(30)
            # counted on the store itself once the server is gone: what a restart would find
            done = EmbeddedStore(store, read_only=True)
            counted(rows[-1], done)
            del done
            print(row(rows[-1]), rows[-1]["errors"] or "", rows[-1]["short"] or "", flush=True)
            print(path_line(rows[-1]), flush=True)
        if args.fuseki_robots:
            from bimloc.query.fuseki import Fuseki, missing_tools
            from bimloc.query.remote import RemoteStore

            if missing_tools():
                print(f"Fuseki skipped: {', '.join(missing_tools())} not on PATH")
            else:
                with Fuseki() as fu:
                    RemoteStore(fu.url, timeout_s=1200).load(nq, ox.RdfFormat.N_QUADS)
                    rows.append(
                        fleet(
                            fu.url,
                            "fuseki",
                            args.fuseki_robots,
                            args.seconds,
                            args.processes,
                            storey,
                            feats,
                            poses,
                            fu.proc.pid if fu.proc else None,
                        )
                    )
                    counted(rows[-1], RemoteStore(fu.url, timeout_s=600))
                    big = big_batches(RemoteStore(fu.url, timeout_s=600), feats)
                print(row(rows[-1]), rows[-1]["errors"] or "", rows[-1]["short"] or "", flush=True)
                print(path_line(rows[-1]), flush=True)
                print(big, flush=True)
        print()
        print(HEADER)
        for r in rows:
            print(row(r))


if __name__ == "__main__":
    main()
