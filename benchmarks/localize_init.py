"""``--initial-pose auto``: how often it finds the first pose, how often it refuses, how often it
is wrong, and how long it takes: the global search alone (its best pose, refused where a rival
scores within ``margin``) beside the full path (every candidate tracked over the first
``verify_distance`` metres, ``bimloc.localizer.autoinit``), on the same drives.

- Own drives: short seeded drives of bimloc's simulator (clutter, people, drifting odometry)
  from random free-space starts (random heading) on the example building and Office_A's two
  storeys; found = within ``--tolerance`` m and 0.1 rad of the truth at the first scan.
- A check on data bimloc did not make: the validation drives (Office_A Level 2), without
  their ``initial_pose_guess``.

CPU seconds of this process are printed beside wall clock (the machine may be shared).
Usage: ``.venv/bin/python benchmarks/localize_init.py [--trials 6] [--length 14]``
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from localize import map_source  # the in-memory map query the benchmarks share

from bimloc.core import se2
from bimloc.core.bag import BagReplay
from bimloc.core.tum import read_tum
from bimloc.localizer.autoinit import drive_window, find_initial_pose
from bimloc.localizer.config import GlobalConfig, LocalizerConfig
from bimloc.localizer.globalloc import first_scans, global_localise, likelihood_field
from bimloc.sim.bag import write_bag
from bimloc.sim.config import OdometryConfig, SimConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.scenario import simulate
from bimloc.sim.scenarios import model_path, storey_map

MIN_FACE = 1.2  # m: shortest segment trusted as a wall (the benchmarks' in-memory maps)
VALIDATION = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "validation"
STOREYS = [("example", "Level 0"), ("office_a", "Level 1"), ("office_a", "Level 2")]


Row = tuple[str, float, float, str]  # outcome (found | refused | wrong), CPU s, wall s, why


def _outcome(pose, reason: str, truth0: np.ndarray, tol: float, cpu: float, wall: float) -> Row:
    at = f"(truth x={truth0[0]:.2f} y={truth0[1]:.2f} yaw={truth0[2]:.2f})"
    if pose is None:
        return "refused", cpu, wall, f"{reason} {at}"
    err = float(np.hypot(*(pose[:2] - truth0[:2])))
    ok = err <= tol and abs(float(se2.wrap(pose[2] - truth0[2]))) <= 0.1
    return ("found" if ok else "wrong"), cpu, wall, f"{err:.2f} m off; {reason} {at}"


def trial(bag: Path, feats, truth0: np.ndarray, cfg: LocalizerConfig, tol: float) -> tuple[Row, Row]:
    """The search alone, and the search verified by tracking, on one drive."""
    g = cfg.global_search
    w0 = time.perf_counter()
    with BagReplay(bag) as b:
        r = global_localise(feats, first_scans(b.scans(), g), b.sensor, g)
        alone = _outcome(r.pose, r.reason, truth0, tol, r.seconds, time.perf_counter() - w0)
        w0, c0 = time.perf_counter(), time.process_time()
        scans = drive_window(b.scans(), g.verify_distance)
        pose, why = find_initial_pose(scans, feats, map_source(feats), b.sensor, MIN_FACE, cfg)
    return alone, _outcome(pose, why, truth0, tol, time.process_time() - c0, time.perf_counter() - w0)


def summary(title: str, rows: list[Row]) -> None:
    n = len(rows)
    count = {k: sum(r[0] == k for r in rows) for k in ("found", "refused", "wrong")}
    cpu = np.array([r[1] for r in rows])
    wall = np.array([r[2] for r in rows])
    print(
        f"{title}: found {count['found']}/{n}, refused {count['refused']}, wrong {count['wrong']}; "
        f"CPU s median {np.median(cpu):.1f} max {cpu.max():.1f}, wall s median {np.median(wall):.1f}"
    )
    for r in rows:
        if r[0] != "found":
            print(f"  {r[0]}: {r[3]}")


def own_drives(trials: int, cfg: LocalizerConfig, tol: float, length: float, models: list[str]) -> None:
    for model, storey in [m for m in STOREYS if m[0] in models]:
        try:
            feats = storey_map(model_path(model), storey)
        except Exception as exc:  # the shared models may be absent
            print(f"{model} {storey}: skipped ({exc})")
            continue
        field = likelihood_field([f for f in feats if f.perceivable], cfg.global_search)
        fy, fx = np.nonzero(field.free)
        rng = np.random.default_rng(7)
        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            for seed in range(trials):
                i = int(rng.integers(len(fx)))
                start = (
                    field.x0 + fx[i] * field.res,
                    field.y0 + fy[i] * field.res,
                    float(rng.uniform(-np.pi, np.pi)),
                )
                sim_cfg = SimConfig(
                    trajectory=TrajectoryConfig(length=length, start=start),
                    odometry=OdometryConfig(scale_error=0.03, yaw_scale_error=0.015, heading_bias=0.003),
                    world=WorldConfig(clutter=4, people=2),
                )
                try:
                    run = simulate(feats, sim_cfg, seed=seed)
                except Exception as exc:  # no drivable loop from this start
                    print(f"  seed {seed}: no drive from {np.round(start, 2)} ({type(exc).__name__})")
                    continue
                bag = write_bag(run, Path(tmp) / f"r{seed}.bag", "ros1")
                rows.append(trial(bag, feats, run.scan_truth[0], cfg, tol))
        if rows:
            title = f"{model} {storey} ({len(feats)} features), own drives from random starts"
            summary(f"{title}, search alone", [r[0] for r in rows])
            summary(f"{title}, verified by tracking", [r[1] for r in rows])


def validation(cfg: LocalizerConfig, tol: float) -> None:
    drives = sorted(VALIDATION.glob("*/truth.json"))
    if not drives:
        print(f"validation drives: skipped ({VALIDATION} not found)")
        return
    feats = storey_map(model_path("office_a"), json.loads(drives[0].read_text())["storey"])
    rows = []
    for d in drives:
        t, p = read_tum(d.parent / "truth.tum")
        with BagReplay(d.parent / "run.bag") as b:
            t0 = next(iter(b.scans())).stamp
        rows.append(trial(d.parent / "run.bag", feats, p[int(np.argmin(np.abs(t - t0)))], cfg, tol))
        for kind, row in zip(("search alone", "verified"), rows[-1], strict=True):
            print(f"  {d.parent.name} {kind}: {row[0]}, {row[1]:.1f} s CPU: {row[3]}")
    title = "validation drives (Office_A Level 2, initial_pose_guess not used)"
    summary(f"{title}, search alone", [r[0] for r in rows])
    summary(f"{title}, verified by tracking", [r[1] for r in rows])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--length", type=float, default=14.0, help="m driven from each random start")
    ap.add_argument("--models", nargs="*", default=["example", "office_a"], help="own buildings to drive")
    ap.add_argument("--no-validation", action="store_true")
    ap.add_argument("--tolerance", type=float, default=0.3, help="m")
    ap.add_argument("--set", nargs="*", default=[], help="GlobalConfig overrides, e.g. window_distance=3")
    args = ap.parse_args()
    g = GlobalConfig(**dict((k, float(v)) for k, v in (kv.split("=") for kv in args.set)))
    cfg = LocalizerConfig(global_search=g)
    own_drives(args.trials, cfg, args.tolerance, args.length, args.models)
    if not args.no_validation:
        validation(cfg, args.tolerance)


if __name__ == "__main__":
    main()
