"""Ground truth and the run's description, beside the bag: a TUM trajectory file
(``t x y z qx qy qz qw``, read by evo) and the companion JSON listing what was perturbed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from bimloc.sim import sensor
from bimloc.sim.bag import FRAMES, TOPICS
from bimloc.sim.config import to_dict
from bimloc.sim.scenario import SimRun

FORMAT_VERSION = 1


def companion_path(bag: str | Path) -> Path:
    """``run.bag`` -> ``run.bag.json``; a ROS2 bag directory ``run`` -> ``run.json``."""
    p = Path(bag)
    return p.with_name(p.name + ".json")


def tum_lines(times: np.ndarray, poses: np.ndarray) -> str:
    q = np.column_stack(
        [np.zeros(len(poses)), np.zeros(len(poses)), np.sin(poses[:, 2] / 2), np.cos(poses[:, 2] / 2)]
    )
    rows = np.column_stack([times, poses[:, 0], poses[:, 1], np.zeros(len(poses)), q])
    return "".join(
        f"{r[0]:.9f} {r[1]:.6f} {r[2]:.6f} {r[3]:.6f} {r[4]:.9f} {r[5]:.9f} {r[6]:.9f} {r[7]:.9f}\n"
        for r in rows
    )


def write_tum(run: SimRun, path: str | Path) -> Path:
    """base_link in the storey frame at the odometry rate."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.partial")
    tmp.write_text(
        "# t x y z qx qy qz qw  (base_link in map = storey frame)\n" + tum_lines(run.times, run.truth)
    )
    tmp.replace(p)
    return p


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Times and ``(x, y, yaw)`` from a planar TUM file."""
    a = np.loadtxt(path, comments="#", ndmin=2)
    yaw = 2 * np.arctan2(a[:, 6], a[:, 7])
    return a[:, 0], np.column_stack([a[:, 1], a[:, 2], yaw])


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
