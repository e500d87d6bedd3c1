"""Ground truth and the run's description, beside the bag: a TUM trajectory file
(``t x y z qx qy qz qw``, read by evo) and the companion JSON listing what was perturbed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bimloc.core import tum
from bimloc.core.files import write_atomic
from bimloc.sim import sensor
from bimloc.sim.bag import FRAMES, TOPICS
from bimloc.sim.config import to_dict
from bimloc.sim.scenario import SimRun

FORMAT_VERSION = 1


def companion_path(bag: str | Path) -> Path:
    """``run.bag`` -> ``run.bag.json``; a ROS2 bag directory ``run`` -> ``run.json``."""
    p = Path(bag)
    return p.with_name(p.name + ".json")


def write_tum(run: SimRun, path: str | Path) -> Path:
    """base_link in the storey frame at the odometry rate."""
    return tum.write_tum(path, run.times, run.truth, "base_link in map = storey frame")


def describe(run: SimRun, **extra: Any) -> dict[str, Any]:
    """Everything a consumer needs to score against this run, JSON-ready."""
    lid = run.config.lidar
    m = run.motion
    return {
        "format": "bimloc-sim",
        "version": FORMAT_VERSION,
        "seed": run.seed,
        **extra,
        "start_time": float(run.times[0]),
        "duration": float(run.times[-1] - run.times[0]),
        "length_m": m.length,
        "laps": m.laps,
        "closed_loop": m.closed,
        "start_pose": [float(v) for v in run.truth[0]],
        "scans": len(run.scan_times),
        "topics": {k: {"topic": t, "type": ty} for k, (t, ty) in TOPICS.items()},
        "frames": {**FRAMES, "laser": lid.frame_id},
        "laser_mount": {
            "xyz": list(lid.mount_xyz),
            "rpy": list(sensor.mount_rpy(lid)),
            "upside_down": lid.upside_down,
        },
        "perturbations": run.perturbations,
        **as_built_truth(run),
        # a route's turns on the spot (run time, s from the first message) and its goals
        "turns_in_place": [{"start_s": a, "end_s": b, "angle_rad": float(c)} for a, b, c in m.turns],
        "goals": [list(g) for g in m.goals],
        "config": to_dict(run.config),
    }


def as_built_truth(run: SimRun) -> dict[str, Any]:
    """The as-built errors by GlobalId in the validation drives' ``truth.json`` schema:
    ``glass_walls``, ``displaced_walls`` (GlobalId -> [dx, dy], m, storey frame),
    ``missing_walls`` and ``unchanged_walls`` (every other wall of the storey, seen or not);
    walls the model already calls glass are ``modelled_glass_walls``; ``dark_walls`` stand
    where modelled (so they are also unchanged) but swallow many beams."""
    walls = sorted(run.world.walls)
    pert = run.world.perturbations
    glass = sorted(p["global_id"] for p in pert if p["kind"] == "glass" and not p["modelled_as_glass"])
    modelled_glass = sorted(p["global_id"] for p in pert if p["kind"] == "glass" and p["modelled_as_glass"])
    displaced = {p["global_id"]: [p["dx"], p["dy"]] for p in pert if p["kind"] == "displaced"}
    missing = sorted(p["global_id"] for p in pert if p["kind"] == "missing")
    dark = sorted(p["global_id"] for p in pert if p["kind"] == "dark")
    changed = {*glass, *modelled_glass, *displaced, *missing}
    return {
        "glass_walls": glass,
        "displaced_walls": {g: displaced[g] for g in sorted(displaced) if g in walls},
        "displaced_columns": {g: displaced[g] for g in sorted(displaced) if g not in walls},
        "missing_walls": missing,
        "modelled_glass_walls": modelled_glass,
        "unchanged_walls": [g for g in walls if g not in changed],
        "dark_walls": dark,  # unchanged, but many beams return nothing
    }


def write_companion(run: SimRun, path: str | Path, **extra: Any) -> Path:
    """The run's description (:func:`describe`) as JSON beside its bag."""
    return write_atomic(path, json.dumps(describe(run, **extra), indent=2) + "\n")
