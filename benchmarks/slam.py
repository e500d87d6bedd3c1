"""SLAM and comparison figures (issue 6).

1. Simulated runs (bimloc.sim, ring corridor with glass, displaced walls 0.1-0.5 m, furniture,
   walkers): SLAM trajectory error against ground truth, with raw odometry as the baseline
   measured in the same run; comparison precision/recall against the known perturbations.
2. Real CARMEN logs (../shared/data/slam-benchmark): SLAM from raw odometry + scans, and its
   relation error against the logs' CORRECTED poses. Those poses are a SLAM result (a particle
   filter), not surveyed ground truth, and the pairs are ours (consecutive keyframes and random
   pairs), not Kümmerle's relations files (absent here): the figures are consistency with a
   reference, not accuracy. Cartographer's published 2.3 cm (Intel) / 4.5 cm (fr079) are on
   Kümmerle's relations and are not directly comparable. Map crispness: occupied 5 cm cells of
   the same returns placed by our poses vs the reference poses (ratio 1.0 = as crisp).

Run: .venv/bin/python benchmarks/slam.py [--quick] [--sim | --real] [--logs=intel,aces]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from bimloc.mapping.carmen import read_carmen
from bimloc.mapping.metrics import (
    consecutive_pairs,
    occupied_cells,
    random_pairs,
    relation_error,
    trajectory_error,
)
from bimloc.mapping.pipeline import map_and_compare
from bimloc.mapping.score import score
from bimloc.mapping.slam import run_slam
from bimloc.mapping.sources import from_sim
from bimloc.sim.config import LidarConfig, SimConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.scenario import simulate
from bimloc.sim.synthetic import ring_corridor

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "slam-benchmark"
LOGS = ("intel", "aces", "freiburg-079", "csail")


def simulated(seeds: list[int], length: float) -> None:
    print(
        "== simulated runs (ring corridor 30 x 20 m, glass I-N, 3 random walls displaced 0.1-0.5 m, 4 boxes, 3 walkers)"
    )
    feats = ring_corridor(glass=("I-N",))
    totals = {"correct": 0, "wrong": 0, "false": 0, "reported": 0}
    for seed in seeds:
        cfg = SimConfig(
            world=WorldConfig(displaced_random=3, clutter=4, people=3),
            trajectory=TrajectoryConfig(length=length),
            lidar=LidarConfig(beams=720, rate=20),
        )
        run = simulate(feats, cfg, seed=seed)
        seq = from_sim(run)
        t = time.perf_counter()
        mc = map_and_compare(seq, feats, run.scan_truth[0] + np.array([0.15, -0.1, 0.02]))
        dt = time.perf_counter() - t
        truth = run.scan_truth[mc.slam.keyframes]
        slam = trajectory_error(mc.poses, truth)
        odo = trajectory_error(seq.odom[mc.slam.keyframes], truth)
        s = score(mc.comparison, run)
        disp = {
            p["global_id"]: round(p["normal_offset"], 3)
            for p in run.world.perturbations
            if p["kind"] == "displaced"
        }
        print(
            f"seed {seed}: {len(seq)} scans, {len(mc.poses)} keyframes, {len(mc.slam.loops)} loops, {dt:.1f} s"
        )
        print(
            f"  SLAM ATE rmse {slam['ate_rmse_m'] * 100:.1f} cm (max {slam['ate_max_m'] * 100:.1f}); raw odometry "
            f"{odo['ate_rmse_m'] * 100:.1f} cm; ratio {slam['ate_rmse_m'] / odo['ate_rmse_m']:.3f}"
        )
        print(
            f"  alignment: fitted {mc.alignment.ok}, margin {mc.alignment.margin:.1f} (support over the best fit >10 cm away)"
        )
        print(f"  displaced (normal offsets): {disp}")
        print(f"  comparison: {s.summary()}")
        totals["correct"] += len(s.correct)
        totals["wrong"] += len(s.wrong)
        totals["false"] += len(s.false_alarms)
        totals["reported"] += s.reported
    n = totals["correct"] + totals["wrong"]
    print(
        f"overall: precision {totals['correct'] / max(totals['reported'], 1):.3f}, "
        f"recall {totals['correct'] / max(n, 1):.3f} ({totals['correct']}/{n} perturbed elements right, "
        f"{totals['false']} false alarms on unperturbed elements)"
    )


def real(names: tuple[str, ...], limit: int | None) -> None:
    print("== real CARMEN logs vs their corrected poses (a reference, NOT ground truth)")
    for name in names:
        path = DATA / f"{name}-corrected.log.gz"
        if not path.exists():
            print(f"{name}: skipped, {path} not found")
            continue
        seq = read_carmen(path)
        if limit:
            seq = seq.subset(np.arange(min(limit, len(seq))))
        t = time.perf_counter()
        r = run_slam(seq)
        dt = time.perf_counter() - t
        ref = seq.reference[r.keyframes]
        odo = seq.odom[r.keyframes]
        n = len(ref)
        out = []
        for label, pairs in (("consecutive", consecutive_pairs(n)), ("random", random_pairs(n, 3000))):
            a, b = relation_error(r.poses, ref, pairs), relation_error(odo, ref, pairs)
            out.append(
                f"{label} pairs: {a['rel_trans_m'] * 100:.1f} cm / {a['rel_rot_deg']:.2f} deg "
                f"(raw odometry {b['rel_trans_m'] * 100:.1f} cm / {b['rel_rot_deg']:.2f} deg, ratio {a['rel_trans_m'] / b['rel_trans_m']:.2f})"
            )
        crisp = occupied_cells(r.scans, r.poses) / occupied_cells(r.scans, ref)
        crisp_odo = occupied_cells(r.scans, odo) / occupied_cells(r.scans, ref)
        print(
            f"{name}: {len(seq)} scans, {n} keyframes, {len(r.loops)} loop edges, {r.local_failures} match failures, {dt:.1f} s"
        )
        for line in out:
            print(f"  {line}")
        print(f"  occupied cells vs reference poses: SLAM {crisp:.3f}, raw odometry {crisp_odo:.3f}")


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    only = {a for a in sys.argv[1:] if a in ("--sim", "--real")}
    if not only or "--sim" in only:
        seeds = next((a.split("=", 1)[1].split(",") for a in sys.argv[1:] if a.startswith("--seeds=")), None)
        simulated([int(x) for x in seeds] if seeds else [1] if quick else [1, 2, 3], 60.0 if quick else 110.0)
    logs = next((a.split("=", 1)[1].split(",") for a in sys.argv[1:] if a.startswith("--logs=")), None)
    if not only or "--real" in only:
        real(tuple(logs) if logs else LOGS[:1] if quick else LOGS, 300 if quick else None)
