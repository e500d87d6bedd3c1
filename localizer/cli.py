"""``bimloc localize``, ``bimloc explain``, ``bimloc evaluate``: thin wrappers over the library."""

from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    app.command("localize")(localize)
    app.command("explain")(explain_cmd)
    app.command("evaluate")(evaluate_cmd)


def localize(
    bag: Annotated[Path, typer.Argument(help="ROS1 .bag, ROS2 bag directory (sqlite3 or mcap)")],
    store: Annotated[
        str, typer.Option(help="store directory (from bimloc ingest), or http(s):// endpoint URL")
    ],
    storey: Annotated[str, typer.Option(help="storey name or IRI")],
    initial_pose: Annotated[
        tuple[float, float, float], typer.Option(help="X Y YAW in the storey frame (m, rad)")
    ],
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    trajectory: Annotated[
        Path | None,
        typer.Option(help="write the pose of every scan (TUM) and its covariance beside it (.cov)"),
    ] = None,
    run_id: Annotated[
        str | None, typer.Option(help="name of the run graph (default: bag name + time)")
    ] = None,
    plot: Annotated[Path | None, typer.Option(help="PNG: map, path, associations")] = None,
    config: Annotated[Path | None, typer.Option(help="localizer settings (TOML)")] = None,
    laser_pose: Annotated[
        tuple[float, float, float] | None,
        typer.Option(help="X Y YAW of the laser on the robot, if not in /tf_static"),
    ] = None,
    laser_upside_down: bool = False,
    out_bag: Annotated[
        Path | None,
        typer.Option(help="write the run as a bag for Foxglove / rviz: poses, tf, path, markers, the scans"),
    ] = None,
    bag_format: Annotated[
        str, typer.Option("--format", help="--out-bag format: mcap | ros2-sqlite3 | ros1")
    ] = "mcap",
) -> None:
    """Track the robot through a bag against the storey's map; associations go to the graph."""
    import dataclasses

    import numpy as np
    from rich.progress import Progress

    from bimloc.errors import BimlocError
    from bimloc.localizer.bag import BagReplay, mount_from_pose
    from bimloc.localizer.config import load_config
    from bimloc.localizer.replay import min_face_length, replay
    from bimloc.localizer.writeback import RunWriter
    from bimloc.query import map as qmap
    from bimloc.query.store import open_store
    from bimloc.rosbag import FORMATS
    from bimloc.tum import write_tum

    if bag_format not in FORMATS:
        raise BimlocError(f"unknown --format {bag_format!r} (use one of {', '.join(FORMATS)})")
    cfg = load_config(config)
    kfs: list = []  # keyframes as they leave the horizon, for the flagged walls of --out-bag

    def keyframe_done(kf) -> None:
        writer.keyframe(kf)
        if out_bag is not None:
            kfs.append(kf)

    mount = mount_from_pose(*laser_pose, upside_down=laser_upside_down) if laser_pose else None
    with BagReplay(bag, scan_topic, odom_topic, mount) as replayer:
        gs = open_store(store)
        try:
            storey_iri = qmap.resolve_storey(gs, storey)
            min_face = min_face_length(gs, storey_iri)
            rid = run_id or f"{bag.stem}-{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%S')}"
            writer = RunWriter(
                gs,
                rid,
                bag,
                storey_iri,
                dataclasses.asdict(cfg),
                degenerate_sigma=cfg.horizon.degenerate_sigma,
            )

            def source(x: float, y: float, r: float):
                return qmap.near(gs, storey_iri, x, y, r, "lidar2d")

            if not source(*initial_pose[:2], cfg.query_radius):
                raise BimlocError(
                    f"no perceivable map features within {cfg.query_radius} m of the initial pose {initial_pose[0]} {initial_pose[1]}"
                )
            with Progress(transient=True) as bar:
                task = bar.add_task("localizing", total=replayer.count)
                result = replay(
                    replayer,
                    source,
                    np.array(initial_pose),
                    min_face,
                    cfg,
                    keyframe_done,
                    lambda n: bar.update(task, completed=n),
                )
            summary = _summary(result, writer.count)
            writer.finish(summary)
            map_features = qmap.storey_features(gs, storey_iri) if plot or out_bag else []
        finally:
            gs.close()
    if trajectory:
        from bimloc.localizer.covariance import covariance_path, write_covariances

        write_tum(trajectory, result.times, result.poses)
        if result.covariances is not None:
            write_covariances(covariance_path(trajectory), result.times, result.covariances)
    if plot:
        from bimloc.localizer.plot import plot_run

        plot_run(plot, map_features, result)
    if out_bag:
        from bimloc.localizer.ros.outbag import write_run_bag

        write_run_bag(
            out_bag, bag_format, bag, result, map_features, kfs,
            covariances=result.covariances,
            offset_flag=cfg.noise.offset_flag, scan_topic=scan_topic, odom_topic=odom_topic,
        )  # fmt: skip
    for e in result.events:
        typer.echo(f"bimloc: warning: scan {e.scan}: {e.kind}: {e.message}", err=True)
    typer.echo(
        f"run {rid}: {len(result.poses)} poses, {len(result.detections)} detections, {writer.count} associations, "
        f"{result.seconds:.1f} s for {result.duration:.1f} s of data ({result.realtime_factor:.0f}x real time, "
        f"{result.cpu_realtime_factor:.0f}x per CPU second)"
    )
    if any(e.kind in ("initial-pose",) for e in result.events) and not any(
        e.kind == "relocalised" for e in result.events
    ):
        raise BimlocError(
            "the initial pose does not match the map (off by more than a metre?); the trajectory is not trustworthy",
            bag,
        )


def _summary(result, associations: int) -> dict:
    return {
        "poses": len(result.poses),
        "detections": len(result.detections),
        "associations": associations,
        "seconds": round(result.seconds, 3),
        "realtime_factor": round(result.realtime_factor, 1),
        "cpu_realtime_factor": round(result.cpu_realtime_factor, 1),
        "events": [f"{e.kind}@{e.scan}" for e in result.events],
    }


def explain_cmd(
    store: Annotated[str, typer.Option(help="store directory, or http(s):// endpoint URL")],
    run: Annotated[str, typer.Option(help="run id")],
    at: Annotated[float | None, typer.Option(help="only associations up to this time (unix s)")] = None,
    format: Annotated[str, typer.Option(help="table | json")] = "table",
) -> None:
    """Which building elements did the robot use, how often, and how well did they fit?"""
    from rich.console import Console
    from rich.table import Table

    from bimloc.errors import BimlocError
    from bimloc.localizer.explain import explain
    from bimloc.query.store import open_store

    if format not in ("table", "json"):
        raise BimlocError(f"unknown format {format!r} (table or json)")
    gs = open_store(store, read_only=True)
    try:
        report = explain(gs, run, at)
    finally:
        gs.close()
    if format == "json":
        typer.echo(json.dumps(report, indent=2))
        return
    t = Table(title=f"run {run}" + ("" if report["complete"] else " (INCOMPLETE)"))
    for col in ("GlobalId", "class", "kind", "used", "inliers", "mean residual (sigma)", "wall offset"):
        t.add_column(col)
    for e in report["elements"]:
        off = "" if e["offset"] is None else f"{e['offset'] * 100:.1f} cm"
        t.add_row(
            e["global_id"],
            e["ifc_class"],
            e["kind"],
            str(e["associations"]),
            str(e["inliers"]),
            f"{e['mean_residual']:.2f}",
            off + ("" if e["fits"] else " DOES NOT FIT"),
        )
    console = Console()
    console.print(t)
    u = report["uncertainty"]
    if u["keyframes"]:
        console.print(
            f"pose uncertainty: {u['keyframes']} keyframes, largest position sigma median "
            f"{u['sigma_median'] * 100:.1f} cm, max {u['sigma_max'] * 100:.1f} cm"
        )
    if report["degenerate"]:
        d = Table(title="where nothing in view fixed the pose (DEGENERATE)")
        for col in ("from", "to", "keyframes", "from (x, y)", "to (x, y)", "sigma max", "weak direction"):
            d.add_column(col)
        for s in report["degenerate"]:
            d.add_row(
                s["first"],
                s["last"],
                str(s["keyframes"]),
                f"{s['from'][0]:.2f}, {s['from'][1]:.2f}",
                f"{s['to'][0]:.2f}, {s['to'][1]:.2f}",
                f"{s['sigma_max'] * 100:.1f} cm",
                f"{math.degrees(s['direction']) % 180:.0f} deg",
            )
        console.print(d)


def evaluate_cmd(
    truth: Annotated[Path, typer.Argument(help="ground truth (TUM)")],
    estimate: Annotated[Path, typer.Argument(help="estimate (TUM)")],
    format: Annotated[str, typer.Option(help="text | json")] = "text",
) -> None:
    """ATE (RMSE, max, p95; no alignment: both are in the storey frame) and RPE per metre."""
    from bimloc.localizer.evaluate import accuracy
    from bimloc.tum import read_tum

    tt, tp = read_tum(truth)
    et, ep = read_tum(estimate)
    acc = accuracy(tt, tp, et, ep)
    if format == "json":
        typer.echo(json.dumps(acc.as_dict()))
        return
    typer.echo(
        f"ATE RMSE {acc.ate_rmse * 100:.2f} cm  max {acc.ate_max * 100:.2f} cm  p95 {acc.ate_p95 * 100:.2f} cm  "
        f"yaw RMSE {acc.yaw_rmse:.4f} rad  RPE {acc.rpe_rmse * 100:.2f} cm/{acc.rpe_delta:g} m  ({acc.poses} poses)"
    )
