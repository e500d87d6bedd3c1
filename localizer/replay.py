"""A whole replay: bag -> poses for every scan, detections, lost/found events, write-back.
The CLI and the benchmark call this; it knows nothing about terminals."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bimloc.core.bag import BagReplay
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.horizon import Keyframe
from bimloc.localizer.lost import Event
from bimloc.localizer.pipeline import Detection, Localizer, MapSource


@dataclass
class ReplayResult:
    """A bag replayed through the localizer: a pose per scan (``times`` s, ``poses`` (n, 3) x, y m and
    yaw rad in the storey frame, with their covariances), the detections and events, and the
    time it took against the bag's own span."""

    times: np.ndarray
    poses: np.ndarray
    detections: list[Detection]
    events: list[Event]
    seconds: float  # wall-clock time of the replay
    duration: float  # bag time span
    cpu_seconds: float = 0.0  # this process's CPU time (the honest figure on a shared machine)
    covariances: np.ndarray | None = None  # (n, 3, 3) per pose, storey frame (see covariance.py)

    @property
    def realtime_factor(self) -> float:
        return self.duration / max(self.seconds, 1e-9)

    @property
    def cpu_realtime_factor(self) -> float:
        return self.duration / max(self.cpu_seconds, 1e-9)


def replay(
    bag: BagReplay,
    map_source: MapSource,
    initial_pose: np.ndarray,
    min_face: float,
    cfg: LocalizerConfig,
    on_keyframe_done: Callable[[Keyframe], None] | None = None,
    progress: Callable[[int], None] | None = None,
    reference: bool = False,
) -> ReplayResult:
    """Every scan of the bag through one :class:`Localizer` (``reference``: its unoptimised
    visibility path, for comparisons)."""
    loc = Localizer(
        map_source, bag.sensor, np.asarray(initial_pose, float), min_face, cfg, on_keyframe_done, reference
    )
    times, poses, covs = np.empty(bag.count), np.empty((bag.count, 3)), np.empty((bag.count, 3, 3))
    t0, c0 = time.perf_counter(), time.process_time()
    n = 0
    for scan in bag.scans():
        if n >= len(times):  # msgcount may undercount in a damaged index
            times, poses = np.resize(times, 2 * n), np.resize(poses, (2 * n, 3))
            covs = np.resize(covs, (2 * n, 3, 3))
        times[n], poses[n] = scan.stamp, loc.step(scan)
        covs[n] = loc.covariance(scan.odom)
        n += 1
        if progress is not None:
            progress(n)
    loc.finish()
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    span = float(times[n - 1] - times[0]) if n > 1 else 0.0
    return ReplayResult(times[:n], poses[:n], loc.detections, loc.lost.events, seconds, span, cpu, covs[:n])
