"""What ``bimloc live`` keeps over a long drive, and what publishing its Path costs as the run
goes on: the live node (:class:`bimloc.localizer.ros.live.LiveNode`) is fed bimloc's own
Office_A Level 1 drive (seed 0, the speed benchmark's settings, ``--length`` m) in-process,
message by message in bag order, without Zenoh: its publishers are stand-ins that take the
serialised CDR bytes, so every message is still built and serialised as live.

Printed, every ``--every`` scans: the size of each container the node, its localizer, its
outputs and its latency figures hold (``horizon_memory.deep_size``; the horizon's own tables are
``horizon_memory.py``'s), and the process's resident memory; then the CPU time of building and
serialising one Path message, and its poses, per stretch of the drive. The poses the node
published are compared with the offline replay of the same bag (they must be equal).
Usage: ``.venv/bin/python benchmarks/live_memory.py [--length 1000] [--every 5000] [--save P.npz]``
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import itertools
import time
from pathlib import Path

import numpy as np
from horizon_memory import deep_size, own_drive
from localize_speed import OFFICE, map_source

from bimloc.core.bag import BagReplay
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.replay import replay
from bimloc.localizer.ros import rmw
from bimloc.localizer.ros.live import LiveConfig, LiveNode, Quantiles
from bimloc.localizer.ros.outputs import TOPICS
from bimloc.query import map as qmap

CONTAINERS = (list, tuple, dict, set, collections.deque, np.ndarray)


class Sink:
    """A publisher that keeps only the number of bytes it was given."""

    def __init__(self) -> None:
        self.bytes = 0

    def put(self, payload: bytes, attachment: bytes) -> None:
        self.bytes += len(payload)


def holdings(node: LiveNode) -> dict[str, int]:
    """``owner.attribute`` -> bytes, for the containers (and dataclass-like holders of arrays)
    of the node, its localizer (the horizon left out), outputs and stats; map features are the
    map's and not counted."""
    owners = {"node": node, "loc": node.loc, "outputs": node.outputs, "stats": node.stats}
    out: dict[str, int] = {}
    for who, obj in owners.items():
        if obj is None:
            continue
        for name, v in vars(obj).items():
            if name in (
                "horizon",
                "features",
                "_cache",
                "_geometry_cache",
                "map_source",
                "loc",
                "outputs",
                "stats",
            ):
                continue
            if isinstance(v, CONTAINERS) or dataclasses.is_dataclass(v) or hasattr(v, "__slots__"):
                out[f"{who}.{name}"] = deep_size(v, set())
            elif isinstance(v, Quantiles):
                out[f"{who}.{name}"] = deep_size(vars(v), set())
    return out


def rss_mb() -> float:
    """Resident memory of this process (MB)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def feed(node: LiveNode, bag: Path, scans: int, every: int) -> tuple[list, list, np.ndarray]:
    """Hand the bag's scans, odometry and /tf_static to the node in bag order, as its inbox
    would; returns the samples (scans, m, rss MB, holdings), the Path publishes (m, poses, CPU s)
    and the poses of every scan as published (n, 3), kept in an array made up front for the
    bag's ``scans``, so that the benchmark's own copy does not show in the resident memory."""
    from rosbags.highlevel import AnyReader

    paths: list[tuple[float, int, float]] = []
    published, n = np.empty((scans, 3)), [0]
    travel = [0.0]
    publish = node._publish

    scan = node.outputs.scan

    def kept(t: float, pose: np.ndarray, *rest):
        published[n[0]] = pose
        n[0] += 1
        return scan(t, pose, *rest)

    def timed(stream: str, t_ns: int, msg) -> None:
        c0 = time.thread_time()
        publish(stream, t_ns, msg)
        if stream == "path":
            paths.append((travel[0], len(msg.poses), time.thread_time() - c0))

    node._publish = timed  # type: ignore[method-assign]
    node.outputs.scan = kept  # type: ignore[method-assign]
    node._pubs = {s: (Sink(), typ, rmw.gid(f"bench/{s}"), [0]) for s, (_, typ) in TOPICS.items()}
    handlers = {"/scan": node._on_scan, "/odom": node._on_odom, "/tf_static": node._on_tf_static}
    samples, last, seen = [], None, 0
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in handlers]
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/odom":
                p = msg.pose.pose.position
                if last is not None:
                    travel[0] += float(np.hypot(p.x - last[0], p.y - last[1]))
                last = (p.x, p.y)
            handlers[conn.topic](msg, time.perf_counter())
            node._process(time.perf_counter())
            if conn.topic == "/scan":
                seen += 1
                if seen % every == 0:
                    samples.append((seen, travel[0], rss_mb(), holdings(node)))
    node.close()
    samples.append((seen, travel[0], rss_mb(), holdings(node)))
    return samples, paths, published[: n[0]]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=1000.0, help="Level 1 simulated drive (m)")
    ap.add_argument("--every", type=int, default=5000, help="scans between samples")
    ap.add_argument("--stretch", type=float, default=100.0, help="m per row of the Path costs")
    ap.add_argument("--save", type=Path, help="write the published poses here (.npz)")
    args = ap.parse_args(argv)
    if not OFFICE.is_file():
        print(f"skipped: {OFFICE} not found (the shared data is absent)")
        return
    with own_drive(args.length) as (gs, st, bag, initial):
        with BagReplay(bag) as b:
            mount, min_face = b.sensor.mount, qmap.min_face_length(gs, st)
            source, cfg = map_source(gs, st), LocalizerConfig()
            c0 = time.process_time()
            offline = replay(b, source, initial, min_face, cfg)
            off_cpu = time.process_time() - c0
        node = LiveNode(
            source, qmap.storey_features(gs, st), min_face, cfg, LiveConfig(),
            initial_pose=initial, mount=mount, warn=lambda s: print("warning:", s),
        )  # fmt: skip
        c0 = time.process_time()
        samples, paths, poses = feed(node, bag, len(offline.poses), args.every)
        live_cpu = time.process_time() - c0
    names = sorted({k for *_, h in samples for k, v in h.items() if v > 10 * 1024})
    print("MB held after " + ", ".join(f"{m:.0f} m" for _, m, _, _ in samples))
    for k in names:
        print(f"  {k:24s} " + " ".join(f"{h.get(k, 0) / 2**20:7.2f}" for *_, h in samples))
    print(f"  {'(resident, process)':24s} " + " ".join(f"{rss:7.1f}" for _, _, rss, _ in samples))
    n, m, _, h = samples[-1]
    _, m0, _, h0 = samples[0]
    km = max(m - m0, 1e-9) / 1000
    print(f"held at the end ({m:.0f} m, {n} scans), and its growth from the first sample per km driven:")
    for k in [*names, None]:
        end, first = (
            (h.get(k, 0), h0.get(k, 0))
            if k
            else (sum(h.get(j, 0) for j in names), sum(h0.get(j, 0) for j in names))
        )
        print(f"  {k or 'together':24s} {end / 2**20:8.2f} MB  {(end - first) / 2**20 / km:+8.2f} MB/km")
    print(f"Path messages: {len(paths)}; CPU ms to build and serialise one (mean), poses in it (last):")
    edges = np.arange(0.0, max(m, args.stretch) + args.stretch, args.stretch)
    for lo, hi in itertools.pairwise(edges):
        rows = [(k, c) for d, k, c in paths if lo <= d < hi]
        if rows:
            print(
                f"  {lo:6.0f}-{hi:4.0f} m  {np.mean([c for _, c in rows]) * 1e3:8.2f} ms  {rows[-1][0]:6d} poses"
            )
    total = sum(c for *_, c in paths)
    print(
        f"  all Path messages {total:.1f} s CPU of the live run's {live_cpu:.1f} s (offline replay {off_cpu:.1f} s)"
    )
    same = len(poses) == len(offline.poses) and np.array_equal(poses, np.asarray(offline.poses))
    diff = float(np.abs(poses - offline.poses).max()) if len(poses) == len(offline.poses) else float("nan")
    print(
        f"live = offline: {len(poses)} of {len(offline.poses)} poses, identical {same} (largest difference {diff:.3g})"
    )
    if args.save:
        np.savez(args.save, poses=poses)
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
