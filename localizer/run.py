"""Localizing a bag against a stored map: the library entry point behind ``bimloc localize``.

It opens the store, replays the bag (:mod:`bimloc.localizer.replay`), writes the associations
back as the run's graph (:mod:`bimloc.localizer.writeback`) and the trajectory and plot beside
it. It never prints: the CLI reports the :class:`LocalizeRun` it returns.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from bimloc.core.errors import BimlocError
from bimloc.core.files import check_writable
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.replay import ReplayResult


@dataclass(frozen=True)
class LocalizeRun:
    """One stored localization run: its id, the replay, the associations written to its run graph,
    and what the global search said when it found the initial pose."""

    run_id: str
    result: ReplayResult
    associations: int  # written to the run graph
    initial: str = ""  # what the global search found, for an automatic initial pose


def summary(result: ReplayResult, associations: int) -> dict:
    """The run's figures as recorded in its catalog entry."""
    return {
        "poses": len(result.poses),
        "detections": len(result.detections),
        "associations": associations,
        "seconds": round(result.seconds, 3),
        "realtime_factor": round(result.realtime_factor, 1),
        "cpu_realtime_factor": round(result.cpu_realtime_factor, 1),
        "events": [f"{e.kind}@{e.scan}" for e in result.events],
    }


def localize_bag(
    bag: Path,
    store: str,
    storey: str,
    initial_pose: tuple[float, float, float] | None,
    cfg: LocalizerConfig,
    *,
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    mount: np.ndarray | None = None,
    run_id: str | None = None,
    trajectory: Path | None = None,
    plot: Path | None = None,
    out_bag: Path | None = None,
    bag_format: str = "mcap",
    progress: Callable[[int, int], None] | None = None,
) -> LocalizeRun:
    """Track the robot through ``bag`` from ``initial_pose`` (x, y in m, yaw in rad, storey
    frame; None: found by :mod:`bimloc.localizer.globalloc`) against the storey's map in ``store``; ``progress(done, total)`` counts scans.
    ``trajectory`` gets the pose of every scan (TUM), its covariance beside it (``.cov``) and
    the settings used (``<stem>.config.toml``).
    ``out_bag`` also writes the run as a bag (``bag_format``) for Foxglove / rviz."""
    from bimloc.core.bag import BagReplay
    from bimloc.core.rosbag import FORMATS
    from bimloc.core.tum import write_tum
    from bimloc.localizer.replay import replay
    from bimloc.localizer.writeback import RunWriter
    from bimloc.query import map as qmap
    from bimloc.query.follow import follow
    from bimloc.query.open import opened

    if bag_format not in FORMATS:
        raise BimlocError(f"unknown --format {bag_format!r} (use one of {', '.join(FORMATS)})")
    check_writable(trajectory, plot, out_bag)  # before the run is done and stored for nothing
    kfs: list = []  # keyframes as they leave the horizon, for the flagged walls of out_bag

    def keyframe_done(kf) -> None:
        writer.keyframe(kf)
        if out_bag is not None:
            kfs.append(kf)

    with BagReplay(bag, scan_topic, odom_topic, mount) as replayer, opened(store) as gs, ExitStack() as stack:
        storey_iri = qmap.resolve_storey(gs, storey)
        min_face = qmap.min_face_length(gs, storey_iri)
        rid = run_id or f"{bag.stem}-{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%S')}"
        writer = RunWriter(
            gs, rid, bag, storey_iri, dataclasses.asdict(cfg), degenerate_sigma=cfg.horizon.degenerate_sigma
        )

        # the storey's map read once and held here, following the graph's changes (a switch
        # made during the run is respected from the next detection on)
        source, follower = follow(gs, storey_iri, "lidar2d")
        stack.callback(lambda: follower and follower.stop())
        found = ""
        if initial_pose is None:  # --initial-pose auto: a global search over the storey
            from bimloc.localizer.autoinit import auto_initial_pose

            feats = qmap.storey_features(gs, storey_iri)
            pose, found = auto_initial_pose(replayer, feats, source, min_face, cfg)
            initial_pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        if not source(*initial_pose[:2], cfg.query_radius):
            raise BimlocError(
                f"no perceivable map features within {cfg.query_radius} m of the initial pose {initial_pose[0]} {initial_pose[1]}"
            )
        total = replayer.count
        result = replay(
            replayer,
            source,
            np.array(initial_pose),
            min_face,
            cfg,
            keyframe_done,
            (lambda n: progress(n, total)) if progress else None,
        )
        writer.finish(summary(result, writer.count))
        map_features = qmap.storey_features(gs, storey_iri) if plot or out_bag else []
    if trajectory:
        from bimloc.core.config import used_path, write_used
        from bimloc.localizer.covariance import covariance_path, write_covariances

        write_tum(trajectory, result.times, result.poses)
        write_used(cfg, used_path(trajectory))
        if result.covariances is not None:
            write_covariances(covariance_path(trajectory), result.times, result.covariances)
    if plot:
        from bimloc.localizer.plot import plot_run

        plot_run(plot, map_features, result)
    if out_bag:
        from bimloc.localizer.ros.outbag import write_run_bag

        write_run_bag(
            out_bag, bag_format, replayer, result, map_features, kfs,
            covariances=result.covariances,
            offset_flag=cfg.noise.offset_flag,
        )  # fmt: skip
    return LocalizeRun(rid, result, writer.count, found)


def lost_at_start(result: ReplayResult) -> bool:
    """The initial pose did not match the map and the run never relocalised."""
    kinds = {e.kind for e in result.events}
    return "initial-pose" in kinds and "relocalised" not in kinds
