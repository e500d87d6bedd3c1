"""Ground truth and the run's description, beside the bag: a TUM trajectory file
(``t x y z qx qy qz qw``, read by evo) and the companion JSON listing what was perturbed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bimloc import tum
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
        "config": to_dict(run.config),
    }


def write_companion(run: SimRun, path: str | Path, **extra: Any) -> Path:
    p = Path(path)
    tmp = p.with_name(f".{p.name}.partial")
    tmp.write_text(json.dumps(describe(run, **extra), indent=2) + "\n")
    tmp.replace(p)
    return p
