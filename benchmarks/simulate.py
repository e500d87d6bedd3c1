"""Simulator speed: scans per second for a ~100 m run, against the target (a 100 m run, about
6,000 scans, in under 30 s) and against brute-force ray casting measured in the same run.

    .venv/bin/python benchmarks/simulate.py [--real] [--seeded]
        --real: also Office_A, the largest model
        --seeded: the time to generate the seeded drives benchmarks use (bimloc.sim.scenarios:
        random route with in-place turns, displaced walls, glass, drift, dropouts, people), from
        the IFC to the bag, uncached, on the example building, Office_A Level 1 and 2, the duplex

Scenarios: the synthetic ring corridor (bimloc.sim.synthetic), the example building
(examples/building.ifc through ingest, if importable) and, with --real, the storey of
../shared/data/ifc/Office_A_20110811.ifc with the most walls.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bimloc.sim import SimConfig, sensor, simulate
from bimloc.sim.config import TrajectoryConfig, WorldConfig
from bimloc.sim.synthetic import ring_corridor

REPO = Path(__file__).resolve().parents[1]
TARGET_SCANS, TARGET_S = 6000, 30.0


def brute_force(poses: np.ndarray, segs: np.ndarray, cfg) -> float:
    """Seconds per scan casting every beam against every segment (the naive numpy baseline)."""
    xy, yaw = sensor.laser_origins(poses, cfg)
    ang = sensor.base_angles(cfg)
    p, e = segs[:, :2], segs[:, 2:] - segs[:, :2]
    t0 = time.perf_counter()
    for o, th in zip(xy, yaw, strict=True):
        d = np.stack([np.cos(th + ang), np.sin(th + ang)], axis=1)[:, None]  # (B, 1, 2)
        w = p[None] - o  # (1, S, 2)
        den = d[..., 0] * e[None, :, 1] - d[..., 1] * e[None, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / den
            u = (w[..., 0] * d[..., 1] - w[..., 1] * d[..., 0]) / den
        np.where((t > 0) & (u >= 0) & (u <= 1), t, np.inf).min(axis=1)
    return (time.perf_counter() - t0) / len(poses)


def example_building() -> list | None:
    try:
        from bimloc import ontology
        from bimloc.ingest.reader import open_ifc
        from bimloc.ingest.robotmap import build_map
        from bimloc.query.map import storey_features
        from bimloc.query.store import EmbeddedStore
    except ImportError:
        return None
    return _features(
        REPO / "examples" / "building.ifc",
        "Level 0",
        ontology,
        open_ifc,
        build_map,
        storey_features,
        EmbeddedStore,
    )


def _features(path, storey, ontology, open_ifc, build_map, storey_features, embedded_store) -> list | None:
    if not path.exists():
        return None
    mid = ontology.slug(path.stem)
    store = embedded_store(None)
    store.replace_graphs({ontology.map_graph(mid): build_map(open_ifc(path), mid).ntriples})
    if storey is None:  # the storey with the most wall faces
        rows = store.select(ontology.sparql_prefixes() + "SELECT ?s WHERE { ?s a bot:Storey }")
        maps = [storey_features(store, r["s"].value) for r in rows]
        return max(maps, key=lambda fs: sum(f.kind == "wall_face" for f in fs))
    return storey_features(store, storey)


def office_a() -> list | None:
    from bimloc import ontology
    from bimloc.ingest.reader import open_ifc
    from bimloc.ingest.robotmap import build_map
    from bimloc.query.map import storey_features
    from bimloc.query.store import EmbeddedStore

    path = REPO.parent / "shared" / "data" / "ifc" / "Office_A_20110811.ifc"
    return _features(path, None, ontology, open_ifc, build_map, storey_features, EmbeddedStore)


def bench(name: str, features: list, cfg: SimConfig) -> None:
    t0, c0 = time.perf_counter(), time.process_time()
    run = simulate(features, cfg, seed=1)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = len(run.scan_times)
    rate = n / dt
    sample = run.scan_truth[:: max(1, n // 200)]
    brute = brute_force(sample, run.world.lidar_segments, cfg.lidar)
    t1 = time.perf_counter()
    no_legs = np.zeros((len(sample), 0, 2))
    sensor.true_ranges(sample, run.world.lidar_segments, no_legs, 0.0, cfg.lidar)
    culled = (time.perf_counter() - t1) / len(sample)
    print(
        f"{name:28s} {run.motion.length:6.1f} m {n:6d} scans {len(run.world.lidar_segments):5d} segs "
        f"{dt:6.2f} s (cpu {cpu:6.2f} s)  {rate:5.0f} scans/s  target ratio {TARGET_S / (TARGET_SCANS / rate):5.2f}x "
        f"(6000 scans in {TARGET_SCANS / rate:5.1f} s)  ray casting {1e3 * culled:5.2f} ms/scan, "
        f"{brute / culled:5.1f}x brute force ({1e3 * brute:5.2f} ms/scan)"
    )


SEEDED = (("example", "Level 0"), ("office_a", "Level 1"), ("office_a", "Level 2"), ("duplex", "Level 1"))


def seeded(seed: int) -> None:
    """Generation time of one seeded drive per model, from the IFC (map built in memory) to the
    written bag, truth and as-built JSON, in a scratch cache so nothing is served from out/."""
    import json
    import tempfile

    from bimloc.core.errors import BimlocError
    from bimloc.sim.scenarios import seeded_drive

    print(f"seeded drives (seed {seed}), generated uncached; cpu = this process's own time")
    for model, storey in SEEDED:
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                drive = seeded_drive(model, storey, seed, cache=tmp)
            except BimlocError as exc:
                print(f"  {model} {storey}: skipped: {exc}")
                continue
            dt, cpu = time.perf_counter() - t0, time.process_time() - c0
            doc = json.loads(drive.perturbations.read_text())
        length = doc["path_length_m"]
        print(
            f"  {model:8s} {storey:8s} {length:6.1f} m {doc['scans']:6d} scans "
            f"{len(doc['turns_in_place'])} turns in place, {len(doc['displaced_walls'])} walls displaced "
            f"(max {max(abs(complex(*v)) for v in doc['displaced_walls'].values()):.2f} m), odometry off "
            f"{doc['odometry_drift_max_m']:.1f} m at worst: cpu {cpu:5.1f} s, wall {dt:5.1f} s "
            f"({100 * cpu / length:.1f} cpu s per 100 m)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", action="store_true", help="also the largest real model (Office_A)")
    ap.add_argument("--seeded", action="store_true", help="only the seeded drives' generation time")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    if args.seeded:
        seeded(args.seed)
        return
    cfg = SimConfig(trajectory=TrajectoryConfig(length=100.0))
    busy = SimConfig(trajectory=TrajectoryConfig(length=100.0), world=WorldConfig(clutter=8, people=3))
    print("target: a 100 m run (~6,000 scans) in under 30 s; ratio > 1 meets it (wall clock; cpu")
    print("is the process's own time, what an idle machine would take: the machine may be shared)")
    bench("ring corridor", ring_corridor(), cfg)
    bench("ring corridor + people/clutter", ring_corridor(), busy)
    ex = example_building()
    if ex is not None:
        bench("example building Level 0", ex, busy)
    if args.real:
        real = office_a()
        if real is not None:
            bench("Office_A (most walls)", real, cfg)


if __name__ == "__main__":
    main()
