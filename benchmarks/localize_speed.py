"""Localizer speed on Office_A's large storeys: the current code path beside the reference path
(brute-force visibility, every ray against every face, map arrays rebuilt per query), in the
same run, on the same bags, with ATE for both (the two paths must give the same poses).

- Level 1 (about 1,500 features): a seeded drive of bimloc's own simulator (clutter, people,
  drifting odometry);
- Level 2 (open plan): the independent validation drives in ``../shared/data/validation/``
  (localised from their ``initial_pose_guess``; used here as a speed check, not tuned to).

The machine may be shared: the CPU-time real-time factor (bag seconds per CPU second of this
process) is the figure to trust; wall clock is printed beside it. Target: >= 30x real time.
Single runs on a shared VM vary by about 15 %, so each drive is replayed ``--repeats`` times
(the current and the reference path back to back in each repeat, so both see the same load)
and the median is reported with the min and max; the speed-up is the median of the repeats'
ratios. Usage:
``.venv/bin/python benchmarks/localize_speed.py [--no-reference] [--length 100] [--repeats 3]``
(``benchmarks/localize.py --speed`` runs the same).
"""

from __future__ import annotations

import argparse
import functools
import json
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _ingest import ingest

from bimloc.core.bag import BagReplay
from bimloc.core.tum import read_tum
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.evaluate import accuracy
from bimloc.localizer.replay import ReplayResult, replay
from bimloc.query import map as qmap
from bimloc.query.features import MapFeature
from bimloc.query.map import min_face_length
from bimloc.query.open import open_store
from bimloc.query.store import GraphStore
from bimloc.sim.bag import write_bag
from bimloc.sim.config import OdometryConfig, SimConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.scenario import simulate

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
OFFICE = SHARED / "ifc" / "Office_A_20110811.ifc"
VALIDATION = SHARED / "validation"
SKIP_START = 5.0  # s: the validation README's ATE skips the first 5 s


Drive = tuple[str, str, Path, np.ndarray, tuple[np.ndarray, np.ndarray]]  # title, storey, bag, start, truth


def office_drives(gs: GraphStore, tmp: Path, length: float, validation: bool = True) -> list[Drive]:
    """Office_A's drives in the ingested store ``gs``: the own Level 1 seed-0 drive of
    ``length`` m (its bag written into ``tmp``) and, with ``validation``, the validation drives
    (each from its ``initial_pose_guess``). Truth: (times s, poses (n, 3) storey frame)."""
    l1 = qmap.resolve_storey(gs, "Level 1")
    feats = qmap.storey_features(gs, l1)
    cfg = SimConfig(
        trajectory=TrajectoryConfig(length=length),
        odometry=OdometryConfig(scale_error=0.06, yaw_scale_error=0.02, heading_bias=0.006),
        world=WorldConfig(clutter=8, people=2),
    )
    sim = simulate(feats, cfg, seed=0)
    bag = write_bag(sim, tmp / "l1.bag", "ros1")
    title = f"Office_A Level 1 ({len(feats)} features), simulated seed 0, {length:.0f} m"
    drives: list[Drive] = [(title, l1, bag, sim.scan_truth[0], (sim.scan_times, sim.scan_truth))]
    for d in sorted(VALIDATION.glob("*/truth.json")) if validation else ():
        info = json.loads(d.read_text())
        st = qmap.resolve_storey(gs, info["storey"])
        title = f"Office_A {info['storey']} ({len(qmap.storey_features(gs, st))} features), validation drive {d.parent.name}"
        drives.append(
            (
                title,
                st,
                d.parent / "run.bag",
                np.array(info["initial_pose_guess"]),
                read_tum(d.parent / "truth.tum"),
            )
        )
    return drives


def map_source(gs: GraphStore, storey: str) -> Callable[[float, float, float], list[MapFeature]]:
    """The localizer's map: the storey's lidar-perceivable features within r m of (x, y)."""

    def source(x: float, y: float, r: float) -> list[MapFeature]:
        return qmap.near(gs, storey, x, y, r, "lidar2d")

    return source


def run(bag: Path, source, initial: np.ndarray, min_face: float, reference: bool) -> ReplayResult:
    with BagReplay(bag) as b:
        return replay(b, source, initial, min_face, LocalizerConfig(), reference=reference)


def repeated(
    paths: tuple[str, ...], repeats: int, once: Callable[[bool], ReplayResult]
) -> dict[str, list[ReplayResult]]:
    """Each path (``once(reference)``) ``repeats`` times: the paths back to back within a
    repeat, so a change of the machine's load between repeats reaches both of a ratio's runs."""
    out: dict[str, list[ReplayResult]] = {who: [] for who in paths}
    for _ in range(repeats):
        for who in paths:
            out[who].append(once(who == "reference"))
    return out


def spread(values: list[float], digits: int = 1) -> str:
    """``median (min-max)`` of one figure over the repeats (the median in a column of 6)."""
    lo, mid, hi = min(values), float(np.median(values)), max(values)
    return f"{mid:6.{digits}f} ({lo:.{digits}f}-{hi:.{digits}f})"


def report(name: str, truth: tuple[np.ndarray, np.ndarray], results: dict[str, list[ReplayResult]]) -> dict:
    """Print each path's accuracy and its speed over the repeats; returns path -> (accuracy,
    the repeats' results). Every repeat of a path must give the same poses (the replay is
    deterministic), so accuracy comes from the first."""
    t, p = truth
    out = {}
    for who, runs in results.items():
        res = runs[0]
        keep = res.times >= res.times[0] + SKIP_START
        acc = accuracy(t, p, res.times[keep], res.poses[keep])
        out[who] = (acc, runs)
        same = all(np.array_equal(r.poses, res.poses) for r in runs[1:])
        print(
            f"  {who:9s} ATE RMSE {acc.ate_rmse * 100:5.2f} cm  max {acc.ate_max * 100:5.2f} cm  p95 {acc.ate_p95 * 100:5.2f} cm  "
            f"({res.duration:.0f} s of data, {len(res.poses)} poses, {len(res.detections)} detections; "
            f"{len(runs)} repeat(s){'' if same else ', POSES DIFFER between repeats'})\n"
            f"            median (min-max): {spread([r.cpu_realtime_factor for r in runs])}x real time per CPU second, "
            f"{spread([r.cpu_seconds for r in runs])} s CPU, {spread([r.realtime_factor for r in runs])}x wall clock"
        )
    if "reference" in results:
        new, old = results["current"], results["reference"]
        cpu = [o.cpu_seconds / n.cpu_seconds for n, o in zip(new, old, strict=True)]
        wall = [o.seconds / n.seconds for n, o in zip(new, old, strict=True)]
        diff = float(np.max(np.hypot(*(new[0].poses[:, :2] - old[0].poses[:, :2]).T)))
        print(
            f"  speed-up  {spread(cpu, 2)}x CPU, {spread(wall, 2)}x wall (median (min-max) of the "
            f"same-repeat ratios); largest pose difference current vs reference {diff * 100:.3f} cm"
        )
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-reference", action="store_true", help="skip the reference path")
    ap.add_argument("--length", type=float, default=100.0, help="Level 1 simulated drive (m)")
    ap.add_argument("--repeats", type=int, default=3, help="replays of each drive (median, min, max)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    if not OFFICE.is_file():
        print(f"skipped: {OFFICE} not found (the shared data is absent)")
        return
    paths = ("current",) if args.no_reference else ("current", "reference")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "store"
        err = ingest(OFFICE, store)
        if err:
            raise SystemExit(f"ingest of {OFFICE} failed: {err}")
        gs = open_store(store, read_only=True)
        try:
            drives = office_drives(gs, Path(tmp), args.length)
            for title, st, bag, initial, truth in drives:
                print(title)
                mf = min_face_length(gs, st)
                results = repeated(
                    paths, args.repeats, functools.partial(run, bag, map_source(gs, st), initial, mf)
                )
                rows.append(report(title, truth, results))
        finally:
            gs.close()
    cpu = min(float(np.median([r.cpu_realtime_factor for r in row["current"][1]])) for row in rows)
    print(
        f"target: slowest drive (median of {args.repeats}) {cpu:.1f}x real time per CPU second >= 30x: {cpu >= 30}"
    )


if __name__ == "__main__":
    main()
