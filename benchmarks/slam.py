"""SLAM and comparison figures (issues 6 and 13).

1. Drives (``--drives``): bimloc's own seeded drives (1 % dropouts as real scanners give, random
   displacements 0.1-0.5 m, glass, missing walls, furniture, people; on Office_A and duplex open
   routes with U-turns on the spot) and every validation drive in ../shared/data/validation
   (made by a generator that shares no code with bimloc; a check, never tuned to). Per drive:
   SLAM ATE against the truth (keyframe poses in the storey frame after the BIM alignment, no
   fit), the alignment and the map's self-check, per status precision and recall against the
   listed as-built errors (the recall over the ones a LiDAR on the true path could see: a glass
   or removed wall with nothing behind it in range, or a moved wall never in view, is counted
   apart as unobservable by design, ``mapping.score.unobservable``), displaced-wall offset errors, unchanged walls flagged, and where the
   SLAM trajectory and the BIM localizer's (``replay``, the engine of ``bimloc localize``)
   disagree by more than 10 cm: at how many keyframes the referee decided, and at how many it
   named the one truth says is farther off. The localizer's trajectory goes into the comparison
   as with ``bimloc compare --localized``: keyframes the cross-check distrusts judge no wall.
2. Real CARMEN logs (../shared/data/slam-benchmark): SLAM from raw odometry + scans, and its
   relation error against the logs' CORRECTED poses. Those poses are a SLAM result (a particle
   filter), not surveyed ground truth, and the pairs are ours (consecutive keyframes and random
   pairs), not Kümmerle's relations files (absent here): the figures are consistency with a
   reference, not accuracy. Map crispness: occupied 5 cm cells of the same returns placed by our
   poses vs the reference poses (ratio 1.0 = as crisp).

Run: .venv/bin/python benchmarks/slam.py [--quick] [--slam | --drives | --real] [--only=NAME,..] [--no-localizer]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bimloc.mapping.carmen import read_carmen
from bimloc.mapping.crosscheck import interpolate
from bimloc.mapping.metrics import (
    consecutive_pairs,
    occupied_cells,
    random_pairs,
    relation_error,
    trajectory_error,
)
from bimloc.mapping.pipeline import MapComparison, map_and_compare
from bimloc.mapping.score import StatusScore, expected_from_truth, status_score, unobservable, viewpoints
from bimloc.mapping.slam import run_slam
from bimloc.mapping.sources import from_bag

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
DATA = SHARED / "slam-benchmark"
VALIDATION = SHARED / "validation"
LOGS = ("intel", "aces", "freiburg-079", "csail")


# own seeded drives (bimloc.sim.scenarios: random routes with U-turns on the spot, 10 % odometry
# drift, 1 % dropouts, random walls displaced up to 0.5 m, glass, clutter, people), fixed seeds
OWN = (
    ("office_a", "Level 1", 1),
    ("office_a", "Level 1", 2),
    ("office_a", "Level 2", 3),
    ("office_a", "Level 2", 4),
    ("duplex", "Level 1", 5),
    ("example", "Level 0", 1),
)


class Stores:
    """One store per IFC model, ingested once into a temporary directory."""

    def __init__(self, root: Path) -> None:
        self.root, self.done = root, {}

    def features(self, model: str, storey: str):
        from bimloc.ingest.pipeline import run_ingest
        from bimloc.query.map import min_face_length, resolve_storey, storey_features
        from bimloc.query.open import open_store
        from bimloc.sim.scenarios import EXAMPLE_IFC, model_path

        path = self.root / Path(model).stem
        if model not in self.done:
            ifc = SHARED / "ifc" / model
            run_ingest(ifc if ifc.is_file() or model != EXAMPLE_IFC.name else model_path("example"), path)
            self.done[model] = path
        gs = open_store(str(path))
        try:
            iri = resolve_storey(gs, storey)
            return storey_features(gs, iri), min_face_length(gs, iri)
        finally:
            gs.close()


def _localize(bag: Path, feats, start: np.ndarray, min_face: float) -> tuple[np.ndarray, np.ndarray]:
    import shapely

    from bimloc.core.bag import BagReplay
    from bimloc.localizer.config import LocalizerConfig
    from bimloc.localizer.replay import replay

    tree = shapely.STRtree([f.geometry for f in feats])

    def near(x: float, y: float, r: float):
        return [feats[i] for i in tree.query(shapely.Point(x, y).buffer(r)) if feats[i].perceivable]

    with BagReplay(bag) as b:
        r = replay(b, near, start, min_face, LocalizerConfig())
    return r.times, r.poses


@dataclass
class Row:
    name: str
    kind: str  # own | validation
    ate: float
    ate_max: float
    score: StatusScore
    mc: MapComparison
    cross: dict
    cpu: float


def _outlines(feats) -> dict[str, np.ndarray]:
    """Each element's surfaces as the simulator builds them (wall ends closed by caps), by
    GlobalId: what a ray meets in the model."""
    from bimloc.sim.config import WorldConfig
    from bimloc.sim.world import build_world

    w = build_world(feats, WorldConfig(), np.random.default_rng(0))
    return {g: w.segments[w.owner == i] for i, g in enumerate(w.labels)}


def _evaluate(
    name, kind, seq, feats, start, expected, ignore, truth_t, truth_p, bag, min_face, localize
) -> Row:
    unseeable = unobservable(
        feats, expected, truth_p[viewpoints(truth_p)], seq.max_range, outlines=_outlines(feats)
    )
    localized = _localize(bag, feats, start, min_face) if localize and bag is not None else None
    c0 = time.process_time()
    mc = map_and_compare(seq, feats, start, localized=localized)  # as `bimloc compare --localized`
    cpu = time.process_time() - c0
    keys = mc.slam.scans
    truth = interpolate(keys.stamps, truth_t, truth_p)
    d = np.hypot(*(mc.poses[:, :2] - truth[:, :2]).T)
    d = d[np.isfinite(d)]
    cross: dict = {}
    if mc.cross is not None and localized is not None:
        cc, (lt, lp) = mc.cross, localized
        off = np.nan_to_num(cc.gap, nan=0.0) > cc.threshold
        loc = interpolate(keys.stamps, lt, lp)
        e_slam = np.hypot(*(mc.poses[:, :2] - truth[:, :2]).T)
        e_loc = np.hypot(*(loc[:, :2] - truth[:, :2]).T)
        really = np.where(e_slam > e_loc, "slam", "localizer")
        said = np.where(cc.slam_wrong, "slam", np.where(cc.localizer_wrong, "localizer", "undecided"))
        cross = {
            "summary": cc.summary(),
            "disagree": int(off.sum()),
            "decided": int((said[off] != "undecided").sum()),
            "referee_right": int((said[off] == really[off]).sum()),
            "truly_slam_wrong": int((really[off] == "slam").sum()),
            "loc_ate_m": float(np.sqrt(np.nanmean(e_loc**2))),
        }
    return Row(
        name,
        kind,
        float(np.sqrt(np.mean(d**2))),
        float(d.max()),
        status_score(mc.comparison, expected, ignore=ignore, unseeable=unseeable),
        mc,
        cross,
        cpu,
    )


def file_drive(name: str, kind: str, d: Path, stores: Stores, localize: bool) -> Row:
    """A drive on disk in the validation schema: run.bag, truth.tum, truth.json."""
    from bimloc.core.tum import read_tum

    truth = json.loads((d / "truth.json").read_text())
    feats, min_face = stores.features(truth["model"], truth["storey"])
    t, p = read_tum(d / "truth.tum")
    start = np.array(truth["initial_pose_guess"], float)
    seq = from_bag(d / "run.bag")
    expected, ignore = expected_from_truth(truth)
    return _evaluate(name, kind, seq, feats, start, expected, ignore, t, p, d / "run.bag", min_face, localize)


def _fmt(v: float) -> str:
    return f"{v:.2f}"


def drives(quick: bool, only: set[str], localize: bool) -> None:
    print("== drives: own seeded (1 % dropouts) and validation (not made by bimloc; a check)")
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as tmp:
        stores = Stores(Path(tmp))
        from bimloc.sim.scenarios import seeded_drive

        todo = [(f"{m}-{st.replace(' ', '')}-s{seed}", m, st, seed) for m, st, seed in OWN]
        todo = [x for x in todo if not only or x[0] in only]
        for name, m, st, seed in todo[:2] if quick else todo:
            rows.append(file_drive(name, "own", seeded_drive(m, st, seed).bag.parent, stores, localize))
            _print(rows[-1])
        for d in sorted(VALIDATION.glob("*/truth.json")) if VALIDATION.exists() else []:
            if not only or d.parent.name in only:
                rows.append(file_drive(d.parent.name, "validation", d.parent, stores, localize))
                _print(rows[-1])
    print()
    print(
        "| drive | kind | SLAM ATE rmse / max cm | alignment inlier / margin | distrusted kf: self-check / cross-check / of | displaced P / R | absent P / R | unobservable by design (status) | offset err max cm | unchanged flagged | SLAM vs localizer >10 cm: keyframes / referee decided / right | CPU s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        s, a = r.score, r.mc.alignment
        off = max(s.offset_errors.values(), default=float("nan")) * 100
        x = f"{r.cross['disagree']} / {r.cross['decided']} / {r.cross['referee_right']}" if r.cross else "-"
        print(
            f"| {r.name} | {r.kind} | {r.ate * 100:.1f} / {r.ate_max * 100:.1f} | {a.inlier_ratio:.2f} / {a.margin:.1f} | "
            f"{_distrust(r.mc)} | {_fmt(s.precision['displaced'])} / {_fmt(s.recall['displaced'])} | "
            f"{_fmt(s.precision['absent'])} / {_fmt(s.recall['absent'])} | {_apart(s)} | {off:.1f} | {len(s.unchanged_flagged)} | {x} | {r.cpu:.0f} |"
        )
    for kind in ("own", "validation"):
        sub = [r for r in rows if r.kind == kind]
        if sub:
            print(f"{kind}: {_targets(sub)}")


def _apart(s: StatusScore) -> str:
    """How many as-built errors no LiDAR on the path could see, and the statuses they got."""
    if not s.unobservable:
        return "0"
    got = sorted(set(s.unobservable.values()))
    return f"{len(s.unobservable)} ({', '.join(got)})"


def _distrust(mc: MapComparison) -> str:
    """Keyframes distrusted by the map's self-check, by the cross-check, and how many in all."""
    cross = int(mc.cross.distrusted.sum()) if mc.cross is not None else "-"
    return f"{int(mc.check.distrusted.sum())} / {cross} / {len(mc.poses)}"


def _targets(rows: list[Row]) -> str:
    out = []
    for st in ("displaced", "absent"):
        p = min(r.score.precision[st] for r in rows)
        rc = min(r.score.recall[st] for r in rows)
        out.append(
            f"{st} precision min {p:.2f} (>= 0.95 {'met' if p >= 0.95 else 'NOT met'}), recall min {rc:.2f} (>= 0.9 {'met' if rc >= 0.9 else 'NOT met'})"
        )
    off = max((max(r.score.offset_errors.values(), default=0.0) for r in rows), default=0.0)
    fl = max(len(r.score.unchanged_flagged) for r in rows)
    ate = max(r.ate for r in rows)
    out.append(f"offset error max {off * 100:.1f} cm (<= 3 {'met' if off <= 0.03 else 'NOT met'})")
    out.append(f"unchanged flagged max {fl} per drive (<= 1 {'met' if fl <= 1 else 'NOT met'})")
    out.append(f"SLAM ATE max {ate * 100:.1f} cm (<= 5 {'met' if ate <= 0.05 else 'NOT met'})")
    apart = sum(len(r.score.unobservable) for r in rows)
    out.append(f"recall over the errors a LiDAR on the path could see; {apart} unobservable by design apart")
    return "; ".join(out)


def _print(r: Row) -> None:
    s = r.score
    print(
        f"{r.name} ({r.kind}): {len(r.mc.slam.scans)} keyframes, {len(r.mc.slam.loops)} loops, SLAM ATE {r.ate * 100:.1f} cm, {r.cpu:.0f} CPU s"
    )
    print(
        f"  alignment inlier {r.mc.alignment.inlier_ratio:.3f} margin {r.mc.alignment.margin:.2f}; self-check: {r.mc.check.weak_alignment or 'strong'}, "
        f"{int(r.mc.check.distrusted.sum())} keyframes distrusted"
        + (f", the cross-check {int(r.mc.cross.distrusted.sum())}" if r.mc.cross is not None else "")
    )
    print(
        f"  precision {s.precision} recall {s.recall} offset errors (m) { {k: round(v, 3) for k, v in s.offset_errors.items()} }"
    )
    why = {e.global_id: e.reason for e in r.mc.comparison.elements}
    missed = [(g, want, got, why.get(g, "")) for g, want, got in s.missed]
    print(f"  missed (GlobalId, expected, got, reason) {missed}; unchanged flagged {s.unchanged_flagged}")
    if s.unobservable:
        print(
            f"  unobservable by design (from the true path: absent with nothing behind in range, displaced never in view; not in the recall): {s.unobservable}"
        )
    if r.cross:
        print(
            f"  {r.cross['summary']}; referee decided {r.cross['decided']} of {r.cross['disagree']}, right at {r.cross['referee_right']} "
            f"(truth: SLAM the farther one at {r.cross['truly_slam_wrong']}); localizer ATE {r.cross['loc_ate_m'] * 100:.1f} cm"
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


def slam_ate(name: str, bag: Path, truth_tum: Path) -> dict[str, float]:
    """SLAM alone (scans + odometry, no BIM, no alignment) on one drive: ATE of the keyframe
    poses against the truth, the map frame put on the truth by the first pose only, with raw
    odometry as the baseline measured in the same run. Prints one line; returns the figures."""
    from bimloc.core.tum import read_tum

    seq = from_bag(bag)
    t, p = read_tum(truth_tum)
    truth = interpolate(seq.stamps, t, p)
    c0 = time.process_time()
    r = run_slam(seq, origin=truth[0])
    cpu = time.process_time() - c0
    ref = truth[r.keyframes]
    ok = np.isfinite(ref).all(1)
    e, o = trajectory_error(r.poses[ok], ref[ok]), trajectory_error(seq.odom[r.keyframes][ok], ref[ok])
    yaw = np.degrees(np.abs(np.angle(np.exp(1j * (r.poses[ok, 2] - ref[ok, 2])))))
    print(
        f"{name}: SLAM ATE {e['ate_rmse_m'] * 100:.1f} cm rmse / {e['ate_max_m'] * 100:.1f} max, heading max "
        f"{yaw.max():.2f} deg (raw odometry {o['ate_rmse_m'] * 100:.0f} cm, ratio {e['ate_rmse_m'] / o['ate_rmse_m']:.4f}); "
        f"{len(r.keyframes)} keyframes, {len(r.loops)} loops ({sum(not x.accepted for x in r.loop_residuals)} removed for their residual), {r.local_failures} match failures, "
        f"{r.degenerate} degenerate, {cpu:.0f} CPU s"
    )
    return {"ate_rmse_m": e["ate_rmse_m"], "ate_max_m": e["ate_max_m"], "heading_max_deg": float(yaw.max())}


def slam_ates(quick: bool, only: set[str]) -> None:
    """:func:`slam_ate` on the own seeded drives and every validation drive."""
    from bimloc.sim.scenarios import seeded_drive

    print("== SLAM alone (no BIM): ATE against the truth, own seeded drives then validation drives")
    own = [(f"{m}-{st.replace(' ', '')}-s{seed}", m, st, seed) for m, st, seed in OWN]
    for name, m, st, seed in [x for x in own if not only or x[0] in only][: 2 if quick else None]:
        bag, truth, _ = seeded_drive(m, st, seed)
        slam_ate(f"{name} (own)", bag, truth)
    for d in sorted(VALIDATION.glob("*/truth.tum")) if VALIDATION.exists() else []:
        if not only or d.parent.name in only:
            slam_ate(f"{d.parent.name} (validation)", d.parent / "run.bag", d)


def _names(text: str) -> set[str]:
    return {n for n in text.split(",") if n}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short drives, one CARMEN log cut to 300 scans")
    ap.add_argument("--slam", action="store_true", help="SLAM ATE of the own and validation drives")
    ap.add_argument("--drives", action="store_true", help="the comparison's scores per drive")
    ap.add_argument("--real", action="store_true", help="the CARMEN logs' consistency")
    ap.add_argument("--only", type=_names, default=set(), metavar="NAME,..", help="only these drives")
    ap.add_argument(
        "--logs",
        type=lambda t: tuple(n for n in t.split(",") if n),
        default=None,
        metavar="LOG,..",
        help=f"CARMEN logs (of {', '.join(LOGS)})",
    )
    ap.add_argument("--no-localizer", action="store_true", help="no BIM localizer, so no cross-check")
    args = ap.parse_args(argv)
    every = not (args.slam or args.drives or args.real)
    if every or args.slam:
        slam_ates(args.quick, args.only)
    if every or args.drives:
        drives(args.quick, args.only, not args.no_localizer)
    if every or args.real:
        logs = args.logs or (LOGS[:1] if args.quick else LOGS)
        real(logs, 300 if args.quick else None)


if __name__ == "__main__":
    main()
