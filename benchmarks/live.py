"""``bimloc live`` on Office_A: latency and real-time margin, beside the offline replay.

A seeded drive of bimloc's own simulator through Office_A (``bimloc.sim.scenarios``, ~40 Hz
scans of 720 beams, 50 Hz odometry, clutter, people, ~10 % odometry drift) is played onto
Zenoh in real time (``bimloc play``: rmw_zenoh's format on 127.0.0.1) while ``bimloc live``
localizes it against an ingested Office_A store, writing the run graph as a replay does.

Printed:
- latency, scan arrival -> pose published (p50, p99), and the part of it spent computing;
- the real-time margin: the scan period over the p99 compute time, and the bag seconds per
  CPU second of the node process (its user + sys time for the whole run, Zenoh included);
- the baseline measured in the same run: ``bimloc localize`` of the same bag (CPU per scan,
  bag seconds per CPU second), and the largest difference between the two trajectories.

The machine may be shared: CPU figures are the comparable ones; wall-clock latency grows with
the load. Bounded in time: one drive of ``--length`` metres (default 30, about a minute of data)
plus one Office_A ingest (cached under ``out/bench-live``).
Usage: ``.venv/bin/python benchmarks/live.py [--length 30] [--seed 1] [--storey "Level 1"]``
"""

from __future__ import annotations

import argparse
import json
import resource
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from bimloc.core.tum import read_tum
from bimloc.sim.scenarios import model_path, seeded_drive

ROOT = Path(__file__).resolve().parents[1]
BIMLOC = [sys.executable, "-c", "from bimloc.cli import main; main()"]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _store(out: Path) -> Path:
    store = out / "office_a-store"
    if not (store / ".complete").exists():
        subprocess.run([*BIMLOC, "ingest", str(model_path("office_a")), "--store", str(store)], check=True)
        (store / ".complete").write_text("")
    return store


def _copy(store: Path, to: Path) -> Path:
    import shutil

    shutil.rmtree(to, ignore_errors=True)
    shutil.copytree(store, to, ignore=shutil.ignore_patterns(".complete"))
    return to


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--length", type=float, default=30.0, help="metres of drive (about 1.7 s per metre)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--storey", default="Level 1")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench-live")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    drive = seeded_drive("office_a", args.storey, args.seed, length=args.length)
    _, truth = read_tum(drive.truth)
    pose = [f"{v:.6f}" for v in truth[0]]
    store = _store(args.out)
    common = ["--storey", args.storey, "--initial-pose", *pose, "--run-id", "bench"]

    # baseline: the offline replay of the same bag
    c0, w0 = _children_cpu(), time.perf_counter()
    off = args.out / "offline.tum"
    subprocess.run(
        [*BIMLOC, "localize", str(drive.bag), "--store", str(_copy(store, args.out / "st-off")), *common,
         "--trajectory", str(off)],
        check=True, capture_output=True,
    )  # fmt: skip
    off_cpu, off_wall = _children_cpu() - c0, time.perf_counter() - w0
    t_off, p_off = read_tum(off)

    # live: node in a subprocess, the player here
    port = _port()
    stats, traj = args.out / "stats.json", args.out / "live.tum"
    c1 = _children_cpu()
    node = subprocess.Popen(
        [*BIMLOC, "live", "--store", str(_copy(store, args.out / "st-live")), *common,
         "--listen", f"tcp/127.0.0.1:{port}", "--connect", "", "--idle-exit", "3",
         "--trajectory", str(traj), "--stats", str(stats)],
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    ready = threading.Event()
    lines: list[str] = []

    def read() -> None:
        for line in node.stderr:
            lines.append(line)
            ready.set() if "ready" in line else None

    threading.Thread(target=read, daemon=True).start()
    if not ready.wait(300):
        node.kill()
        sys.exit("bimloc live did not start: " + "".join(lines))
    from bimloc.localizer.ros.player import play

    played = play(drive.bag, [f"tcp/127.0.0.1:{port}"])
    node.wait(timeout=120)
    live_cpu = _children_cpu() - c1
    if node.returncode != 0:
        sys.exit("bimloc live failed: " + "".join(lines))
    s = json.loads(stats.read_text())
    t_live, p_live = read_tum(traj)
    common_t, i_off, i_live = np.intersect1d(
        np.round(t_off * 1e6), np.round(t_live * 1e6), return_indices=True
    )
    diff = float(np.hypot(*(p_live[i_live, :2] - p_off[i_off, :2]).T).max())
    duration = float(t_off[-1] - t_off[0])
    period = duration / max(len(t_off) - 1, 1)
    print(
        f"Office_A {args.storey}, seeded drive {args.seed}: {args.length:.0f} m, {len(t_off)} scans, {duration:.1f} s of data"
    )
    print(
        f"  live    scan arrival -> pose published p50 {s['latency_ms_p50']:.1f} ms, p99 {s['latency_ms_p99']:.1f} ms "
        f"(computing p50 {s['compute_ms_p50']:.1f} ms, p99 {s['compute_ms_p99']:.1f} ms); played in {played:.1f} s"
    )
    run_cpu = s["cpu_s_running"]
    print(
        f"  margin  scan period {period * 1e3:.1f} ms / p99 compute {s['compute_cpu_ms_p99']:.1f} ms CPU "
        f"({s['compute_ms_p99']:.1f} ms wall) = {period * 1e3 / s['compute_cpu_ms_p99']:.1f}x; while running "
        f"{duration / run_cpu:.1f}x real time per CPU second of the node ({run_cpu:.1f} s CPU, Zenoh threads included; "
        f"start-up {s['cpu_s_startup']:.1f} s CPU, whole process {duration / live_cpu:.1f}x)"
    )
    print(
        f"  offline bimloc localize: {off_cpu:.1f} s CPU / {off_wall:.1f} s wall, {duration / off_cpu:.1f}x real time per CPU "
        f"second (start-up included); live / offline CPU {live_cpu / off_cpu:.2f}x"
    )
    print(
        f"  live = offline: {s['scans']} of {len(t_off)} scans localized live, "
        f"largest position difference over the {len(common_t)} common stamps {diff * 1e3:.4f} mm"
    )


if __name__ == "__main__":
    main()
