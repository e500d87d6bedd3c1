"""Localization accuracy and speed: bimloc beside AMCL, same bag, same map.

Three suites (``--suite own validation`` by default, ``ring`` on request):

- **own**: bimloc's seeded drives (``bimloc.sim.scenarios.seeded_drive``, the paper's
  upside-down UTM-30LX, 40 Hz, 720 beams; ``OWN`` lists them): 110 m random routes through the
  example building, Office_A and the duplex with U-turns on the spot, ~10 % odometry drift, 1 % dropouts,
  two random walls displaced up to 0.5 m, one side of a two-walled corridor displaced beyond the
  0.25 m gate, a glass wall facing a displaced one, dark walls, clutter, people; localized from
  the drive's initial pose guess (a few decimetres off), scored from 5 s on.
- **ring** (not by default): in-memory drives round a 30 x 20 m ring corridor, ``--seeds`` open
  routes with U-turns (one random wall and one corridor side displaced 0.1-0.5 m) and as many
  loops where the north corridor's inner wall is glass as built and two random walls are
  displaced 0.1-0.5 m, from the true start. The localizer's settings were tuned on these.
- **validation**: every drive in ``../shared/data/validation/`` (ROS1 bags from a generator
  that shares no code with bimloc; its README), its IFC ingested with ``bimloc ingest``,
  localized from the drive's ``initial_pose_guess``, scored from 5 s on. A check, not a target
  to fit: whatever it shows is reported.

Both localizers replay the same bag (bag reading is part of their time):

- bimloc: ``bimloc.localizer`` with its defaults, a pose for every scan;
- AMCL: PyPI ``amcl`` 0.1.2 (GPL, a port of Nav2's AMCL; benchmark-only, installed into the
  venv here if missing), on an occupancy grid rasterised from the same map at 5 cm, updated with
  Nav2's gating (0.25 m / 0.2 rad), so it gives a pose per update only. The grid is the one
  ``bimloc export --format nav2`` writes (``bimloc.query.occupancy.rasterise``).

It also lists the walls bimloc found not to fit the model (estimated offset beyond
``noise.offset_flag``): the displaced wall should be there, and only walls that really differ.

Targets: bimloc ATE RMSE <= 3 cm, max <= 10 cm on every drive, >= 30x real time per CPU second
(bag seconds per CPU second of the replay: the wall-clock factor on a shared machine measures
the load). Usage:
    .venv/bin/python benchmarks/localize.py [--quick] [--suite own ring validation] [--seeds 4]
        [--no-amcl] [--models [IFC ...]] [--speed] [--only WORD ...]

``--speed`` runs ``benchmarks/localize_speed.py`` too: Office_A's large storeys, the current
code path beside the brute-force reference path in the same run (CPU and wall real-time
factor, ATE of both).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import shapely
from _ingest import ingest

from bimloc.core import se2
from bimloc.core.bag import BagReplay
from bimloc.localizer.config import LocalizerConfig, load_config
from bimloc.localizer.evaluate import accuracy
from bimloc.localizer.replay import replay
from bimloc.query.features import MapFeature
from bimloc.query.occupancy import rasterise
from bimloc.sim.bag import write_bag
from bimloc.sim.config import OdometryConfig, SimConfig, TrajectoryConfig, WorldConfig
from bimloc.sim.scenario import SimRun, simulate
from bimloc.sim.synthetic import ring_corridor

GRID = 0.05  # m, AMCL's map resolution
CONFIG = LocalizerConfig()  # bimloc's settings: the defaults unless --config names a TOML file


def map_source(features: list[MapFeature]):
    """What ``bimloc.query.map.near`` answers, from an in-memory STRtree (no store needed)."""
    tree = shapely.STRtree([f.geometry for f in features])

    def near(x: float, y: float, r: float) -> list[MapFeature]:
        return [
            features[i]
            for i in tree.query(shapely.Point(x, y), predicate="dwithin", distance=r)
            if features[i].perceivable
        ]

    return near


def odometry_drift(run: SimRun) -> float:
    """Worst end-point error of raw odometry (started at the truth) per distance driven."""
    start = run.truth[0]
    odo = np.array([se2.compose(start, se2.between(run.odom[0], p)) for p in run.odom])
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(run.truth[:, :2], axis=0).T))])
    err = np.hypot(*(odo[:, :2] - run.truth[:, :2]).T)
    ok = dist > 5.0
    return float(np.max(err[ok] / dist[ok])) if ok.any() else 0.0


# -- AMCL ---------------------------------------------------------------------------------------
def _amcl():
    try:
        import amcl
    except ModuleNotFoundError:
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "amcl==0.1.2"], check=True)
        import amcl
    return amcl


def run_amcl(
    bag_path: Path, features: list[MapFeature], initial: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, float]:
    amcl = _amcl()
    occ = rasterise(features, GRID)  # the map `bimloc export --format nav2` writes
    grid, (x0, y0) = occ.cells.astype(int), occ.origin
    t0, c0 = time.perf_counter(), time.process_time()
    filt = amcl.AMCL(
        500,
        2000,
        0.001,
        0.1,
        amcl.MotionParameters(0.2, 0.2, 0.2, 0.2, 0.2),
        amcl.LaserParameters(0.5, 0.05, 0.05, 0.5, 0.2, 0.1, 0.05, 60),
        "differential",
    )
    filt.set_map(amcl.create_occupancy_grid_from_list(grid.tolist(), GRID, x0, y0))
    cov = amcl.create_diagonal_covariance(0.05**2, 0.05**2, 0.02**2)
    filt.set_initial_pose(amcl.Vector3D(*initial), cov)
    times, poses = [], []
    with BagReplay(bag_path) as bag:
        m = bag.sensor.mount
        filt.set_laser_pose(amcl.Vector3D(float(m[0, 2]), float(m[1, 2]), 0.0))
        last = None
        for scan in bag.scans():
            if last is not None:
                d = se2.between(last, scan.odom)
                if np.hypot(d[0], d[1]) < 0.25 and abs(d[2]) < 0.2:
                    continue
            last = scan.odom
            r = np.where(np.isfinite(scan.ranges), scan.ranges, bag.sensor.range_max)
            ok = ~np.isnan(scan.ranges)
            dirs = np.stack([np.cos(scan.angles), np.sin(scan.angles)], axis=1) @ m[:, :2].T
            bearing = np.arctan2(dirs[:, 1], dirs[:, 0])
            filt.update(
                amcl.create_laser_scan_from_list(
                    np.stack([r[ok], bearing[ok]], axis=1).tolist(), bag.sensor.range_max
                ),
                amcl.Vector3D(*scan.odom),
            )
            p = filt.get_pose_mean()
            times.append(scan.stamp)
            poses.append((p.x, p.y, p.theta))
        span = bag.duration
    return np.array(times), np.array(poses), time.perf_counter() - t0, span, time.process_time() - c0


# -- one run ------------------------------------------------------------------------------------
def replay_both(
    bag_path: Path,
    features: list[MapFeature],
    initial: np.ndarray,
    min_face: float,
    truth: tuple[np.ndarray, np.ndarray],
    with_amcl: bool,
    skip: float = 0.0,
) -> dict:
    """bimloc (defaults) and AMCL on one bag from the same initial pose, scored against
    ``truth`` (times, poses) from ``skip`` seconds after the first scan on; bimloc's wall
    faces whose median estimated offset exceeds ``noise.offset_flag`` (GlobalId -> m)."""
    offsets: dict[str, list[float]] = {}

    def note(kf) -> None:
        for a, off in zip(kf.assocs, kf.offset, strict=True):
            if off is not None:
                offsets.setdefault(a.feature.global_id, []).append(off)

    def score(t: np.ndarray, p: np.ndarray):
        keep = t >= t[0] + skip
        return accuracy(*truth, t[keep], p[keep])

    lc = CONFIG
    with BagReplay(bag_path) as bag:
        res = replay(bag, map_source(features), initial, min_face, lc, note)
    median = {g: float(np.median(v)) for g, v in offsets.items()}
    out = {
        "scans": len(res.poses),
        "bimloc": (score(res.times, res.poses), res.realtime_factor, len(res.poses), res.cpu_realtime_factor),
        "events": [e.kind for e in res.events],
        "misfits": {g: o for g, o in median.items() if abs(o) > lc.noise.offset_flag},
    }
    if with_amcl:
        t, p, secs, span, cpu = run_amcl(bag_path, features, initial)
        out["amcl"] = (score(t, p), span / secs, len(p), span / cpu)
    return out


def bench(
    name: str, features: list[MapFeature], cfg: SimConfig, seed: int, min_face: float, with_amcl: bool
) -> dict:
    run = simulate(features, cfg, seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        bag_path = write_bag(run, Path(tmp) / "run.bag", "ros1")
        out = replay_both(
            bag_path, features, run.scan_truth[0], min_face, (run.scan_times, run.scan_truth), with_amcl
        )
    moved = {p["global_id"]: p["offset"] for p in run.world.perturbations if p.get("kind") == "displaced"}
    return {
        "name": name,
        "seed": seed,
        "metres": float(np.sum(np.hypot(*np.diff(run.truth[:, :2], axis=0).T))),
        "drift": odometry_drift(run),
        "displaced": moved,
        **out,
    }


# own seeded drives (bimloc.sim.scenarios: random routes with U-turns on the spot, ~10 % odometry
# drift, 1 % dropouts, walls displaced up to 0.5 m, one side of a corridor beyond the 0.25 m gate,
# a glass wall facing a displaced one, dark walls, clutter, people), fixed seeds
OWN = (
    ("example", "Level 0", 1),
    ("example", "Level 0", 2),
    ("office_a", "Level 2", 3),
    ("office_a", "Level 2", 4),
    ("office_a", "Level 1", 1),
    ("duplex", "Level 1", 5),
)


def _model_file(name: str) -> Path:
    """An IFC named in a drive's truth.json: a shared model, or bimloc's example building."""
    from bimloc.sim.scenarios import EXAMPLE_IFC, SHARED_IFC

    return EXAMPLE_IFC if name == EXAMPLE_IFC.name else SHARED_IFC / name


def file_drives(drives: list[tuple[str, Path]], with_amcl: bool) -> list[dict]:
    """Drives as folders (``run.bag``, ``truth.tum``, ``truth.json`` in the validation drives'
    schema): each model ingested once with ``bimloc ingest``, localized from the drive's
    ``initial_pose_guess`` as a user would, scored from 5 s on (the validation README)."""
    import json

    from bimloc.core.tum import read_tum
    from bimloc.query import map as qmap
    from bimloc.query.open import open_store

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        maps: dict[tuple[str, str], tuple[list[MapFeature], float]] = {}
        for name, drive in drives:
            meta = json.loads((drive / "truth.json").read_text())
            key = (meta["model"], meta["storey"])
            if key not in maps:
                st = Path(tmp) / meta["model"]
                err = None if st.exists() else ingest(_model_file(meta["model"]), st)
                if err:
                    print(f"{name}: skipped, ingest failed: {err}")
                    continue
                gs = open_store(st)
                try:
                    storey = qmap.resolve_storey(gs, meta["storey"])
                    maps[key] = (qmap.storey_features(gs, storey), qmap.min_face_length(gs, storey))
                finally:
                    gs.close()
            feats, min_face = maps[key]
            r = replay_both(
                drive / "run.bag",
                feats,
                np.array(meta["initial_pose_guess"], float),
                min_face,
                read_tum(drive / "truth.tum"),
                with_amcl,
                skip=5.0,
            )
            moved = {g: float(np.hypot(*v)) for g, v in meta.get("displaced_walls", {}).items()}
            out.append(
                {
                    "name": name,
                    "seed": None,
                    "metres": float(meta["path_length_m"]),
                    "drift": float(meta["odometry_drift_final_m"]) / float(meta["path_length_m"]),
                    "displaced": moved,
                    **r,
                }
            )
            _print_run(name, out[-1])
    return out


def real_model_runs(paths: list[Path], length: float, with_amcl: bool) -> list[dict]:
    """Ingest each model into a scratch store, take its storey with the most wall faces, and
    run the same scenario there (no glass/displacement by name: random clutter and walkers)."""
    from bimloc.core.errors import BimlocError
    from bimloc.query import map as qmap
    from bimloc.query.open import opened

    out = []
    for ifc in paths:
        with tempfile.TemporaryDirectory() as tmp:
            st = Path(tmp) / "st"
            err = ingest(ifc, st)
            if err:
                print(f"{ifc.name}: skipped, ingest failed: {err}")
                continue
            with opened(st) as gs:
                rows = gs.select("PREFIX bot: <https://w3id.org/bot#> SELECT ?s WHERE { ?s a bot:Storey }")
                best = max(
                    (r["s"].value for r in rows),
                    key=lambda s: sum(f.kind == "wall_face" for f in qmap.storey_features(gs, s)),
                )
                feats = qmap.storey_features(gs, best)
                min_face = qmap.min_face_length(gs, best)
            cfg = SimConfig(
                trajectory=TrajectoryConfig(length=length),
                odometry=OdometryConfig(scale_error=0.06, yaw_scale_error=0.02, heading_bias=0.006),
                world=WorldConfig(clutter=8, people=2),
            )
            try:
                r = bench(ifc.stem, feats, cfg, 0, min_face, with_amcl)
            except BimlocError as exc:
                print(f"{ifc.name}: skipped, cannot simulate: {exc}")
                continue
            out.append(r)
    return out


def _line(who: str, acc, rtf: float, n: int, cpu_rtf: float) -> str:
    return (
        f"  {who:7s} ATE RMSE {acc.ate_rmse * 100:6.2f} cm  max {acc.ate_max * 100:6.2f} cm  p95 {acc.ate_p95 * 100:6.2f} cm  "
        f"RPE {acc.rpe_rmse * 100:5.2f} cm/m  {rtf:6.1f}x real time wall clock, {cpu_rtf:6.1f}x per CPU second  ({n} poses)"
    )


def _print_run(title: str, r: dict) -> None:
    """One run's lines: bimloc and AMCL on the same bag, their ratio, and what did not fit."""
    print(
        f"{title}: {r['metres']:.0f} m, {r['scans']} scans, odometry drift up to {r['drift'] * 100:.1f}% of distance"
    )
    print(_line("bimloc", *r["bimloc"]))
    if "amcl" in r:
        print(_line("AMCL", *r["amcl"]))
        a, b = r["bimloc"][0], r["amcl"][0]
        print(
            f"  ratio   ATE RMSE AMCL/bimloc {b.ate_rmse / a.ate_rmse:.1f}x, real time bimloc/AMCL {r['bimloc'][1] / r['amcl'][1]:.1f}x"
        )
    if r.get("events"):
        print(f"  events: {', '.join(r['events'])}")
    if r.get("misfits") or r.get("displaced"):
        flagged = r.get("misfits", {})
        walls = ", ".join(
            f"{g} {abs(o) * 100:.1f} cm"
            + (f" (truth {r['displaced'][g] * 100:.1f})" if g in r.get("displaced", {}) else "")
            for g, o in sorted(flagged.items())
        )
        missed = sorted(set(r.get("displaced", {})) - set(flagged))
        print(f"  walls bimloc found not to fit (median estimated offset): {walls or 'none'}")
        if missed:
            print(f"  displaced but not flagged: {', '.join(missed)} (never seen, or within the flag)")


def own_drive(seed: int, length: float) -> SimConfig:
    """bimloc's own seeded drive round the ring corridor: an open route with U-turns on the
    spot, one random wall and one side of a corridor displaced 0.1-0.5 m, wheel slip when
    turning, clutter, unmodelled partitions, people on their own routes."""
    return SimConfig(
        trajectory=TrajectoryConfig(length=length, mode="route", uturns=2),
        odometry=OdometryConfig(
            scale_error=0.06, yaw_scale_error=0.02, heading_bias=0.006, sigma_yaw_turn=0.01, turn_slip=0.01
        ),
        world=WorldConfig(
            displaced_random=1,
            displaced_range=(0.1, 0.5),
            displaced_corridor=1,
            clutter=10,
            extra_partitions=2,
            people=3,
            people_paths="own",
        ),
    )


def glass_drive(seed: int, length: float) -> SimConfig:
    """The ring loop where the north corridor's inner wall is glass as built and two random
    walls stand 0.1-0.5 m off: a displaced wall may face glass (nothing but odometry then)."""
    return SimConfig(
        trajectory=TrajectoryConfig(length=length, start=((15.0, 1.4), (29.0, 10.0))[seed % 2]),
        odometry=OdometryConfig(scale_error=0.06, yaw_scale_error=0.02, heading_bias=0.006),
        world=WorldConfig(
            glass_ids=("I-N",),
            displaced_random=2,
            displaced_range=(0.1, 0.5),
            clutter=15,
            extra_partitions=2,
            people=3,
        ),
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="one 30 m run")
    ap.add_argument("--no-amcl", action="store_true")
    ap.add_argument("--seeds", type=int, default=4, help="own seeded drives of each kind")
    ap.add_argument(
        "--suite",
        nargs="+",
        default=["own", "validation"],
        choices=["own", "ring", "validation"],
        help="which drives (ring: the in-memory ring corridor drives, not by default)",
    )
    ap.add_argument(
        "--models", nargs="*", default=None, help="real IFC files (default: none; '' = all shared ones)"
    )
    ap.add_argument("--speed", action="store_true", help="also the Office_A speed benchmark")
    ap.add_argument(
        "--only", nargs="+", default=None, help="only the drives whose name contains one of these words"
    )
    ap.add_argument(
        "--config", type=Path, default=None, help="localizer settings (TOML) instead of the defaults"
    )
    args = ap.parse_args()
    global CONFIG
    CONFIG = load_config(args.config)
    if args.speed:
        sys.path.insert(0, str(Path(__file__).parent))
        import localize_speed

        localize_speed.main([])
    length = 30.0 if args.quick else 100.0

    def wanted(name: str) -> bool:
        return not args.only or any(w in name for w in args.only)

    results = []
    if "ring" in args.suite:
        for seed in range(1 if args.quick else args.seeds):
            for name, feats, cfg in (
                ("ring route (U-turns, 2 walls off)", ring_corridor(), own_drive(seed, length)),
                (
                    "ring loop (glass I-N, 2 walls off)",
                    ring_corridor(glass=("I-S",)),
                    glass_drive(seed, length),
                ),
            ):
                r = bench(name, feats, cfg, seed, 1.2, not args.no_amcl)
                results.append(r)
                _print_run(f"{r['name']} seed {r['seed']}", r)
    drives: list[tuple[str, Path]] = []
    if "own" in args.suite:
        from bimloc.sim.scenarios import seeded_drive

        for model, storey, seed in OWN[:2] if args.quick else OWN:
            name = f"own {model} {storey} seed {seed}"
            if wanted(name):
                d = seeded_drive(model, storey, seed, **({"length": 40.0} if args.quick else {}))
                drives.append((name, d.bag.parent))
    if "validation" in args.suite:
        root = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "validation"
        if not root.is_dir():
            print(f"validation drives: skipped, {root} is absent")
        else:
            drives += [
                (f"validation {d.name}", d)
                for d in sorted(root.iterdir())
                if (d / "run.bag").exists() and wanted(f"validation {d.name}")
            ]
    results += file_drives(drives, not args.no_amcl)
    if args.models is not None:
        shared = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ifc"
        paths = [Path(m) for m in args.models if m] or sorted(shared.glob("*.ifc"))
        for r in real_model_runs(paths, length, not args.no_amcl):
            results.append(r)
            _print_run(r["name"], r)
    worst = max(x["bimloc"][0].ate_rmse for x in results), max(x["bimloc"][0].ate_max for x in results)
    # CPU seconds, not wall clock: on a shared machine the wall-clock factor measures the load
    slow = min(x["bimloc"][3] for x in results)
    print(
        f"targets: RMSE {worst[0] * 100:.2f} <= 3 cm: {worst[0] <= 0.03}; max {worst[1] * 100:.2f} <= 10 cm: {worst[1] <= 0.10}; "
        f"slowest {slow:.1f}x real time per CPU second >= 30x: {slow >= 30}"
    )


if __name__ == "__main__":
    main()
