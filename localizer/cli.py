"""``bimloc localize``, ``bimloc explain``, ``bimloc evaluate``: thin wrappers over the library."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import click
import typer
from typer.core import TyperCommand


class _PoseOrAuto(TyperCommand):
    """``--initial-pose auto`` (one word) beside ``--initial-pose X Y YAW`` (three numbers):
    the word becomes the hidden flag ``--initial-pose-auto`` before click parses the rest."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        out: list[str] = []
        i = 0
        while i < len(args):
            if args[i] == "--initial-pose" and i + 1 < len(args) and args[i + 1] == "auto":
                out.append("--initial-pose-auto")
                i += 2
                continue
            out.append(args[i])
            i += 1
        return super().parse_args(ctx, out)


def register(app: typer.Typer) -> None:
    app.command("localize", cls=_PoseOrAuto)(localize)
    app.command("explain")(explain_cmd)
    app.command("evaluate")(evaluate_cmd)


def localize(
    bag: Annotated[Path, typer.Argument(help="ROS1 .bag, ROS2 bag directory (sqlite3 or mcap)")],
    store: Annotated[
        str, typer.Option(help="store directory (from bimloc ingest), or http(s):// endpoint URL")
    ],
    storey: Annotated[str, typer.Option(help="storey name or IRI")],
    initial_pose: Annotated[
        tuple[float, float, float] | None,
        typer.Option(
            help="X Y YAW in the storey frame (m, rad), or 'auto': a global search over the storey's free space"
        ),
    ] = None,
    initial_pose_auto: Annotated[bool, typer.Option(hidden=True)] = False,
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
    from bimloc.core.bag import mount_from_pose
    from bimloc.core.errors import BimlocError
    from bimloc.localizer.config import load_config
    from bimloc.localizer.run import localize_bag, lost_at_start

    cfg = load_config(config)
    mount = mount_from_pose(*laser_pose, upside_down=laser_upside_down) if laser_pose else None
    from bimloc.core.progress import bars

    with bars() as bar:
        if not initial_pose_auto and initial_pose is None:
            raise BimlocError("give --initial-pose X Y YAW, or --initial-pose auto to search the storey")
        run = localize_bag(
            bag, store, storey, None if initial_pose_auto else initial_pose, cfg,
            scan_topic=scan_topic, odom_topic=odom_topic, mount=mount, run_id=run_id,
            trajectory=trajectory, plot=plot, out_bag=out_bag, bag_format=bag_format,
            progress=lambda n, total: bar("localizing", n, total),
        )  # fmt: skip
    result = run.result
    for e in result.events:
        typer.echo(f"bimloc: warning: scan {e.scan}: {e.kind}: {e.message}", err=True)
    if run.initial:
        typer.echo(f"bimloc: {run.initial}", err=True)
    typer.echo(
        f"run {run.run_id}: {len(result.poses)} poses, {len(result.detections)} detections, {run.associations} associations, "
        f"{result.seconds:.1f} s for {result.duration:.1f} s of data ({result.realtime_factor:.0f}x real time, "
        f"{result.cpu_realtime_factor:.0f}x per CPU second)"
    )
    if lost_at_start(result):
        raise BimlocError(
            "the initial pose does not match the map (off by more than a metre?); the trajectory is not trustworthy",
            bag,
        )


def explain_cmd(
    store: Annotated[str, typer.Option(help="store directory, or http(s):// endpoint URL")],
    run: Annotated[str, typer.Option(help="run id")],
    at: Annotated[float | None, typer.Option(help="only associations up to this time (unix s)")] = None,
    format: Annotated[str, typer.Option(help="table | json")] = "table",
) -> None:
    """Which building elements did the robot use, how often, and how well did they fit?"""
    from rich.console import Console
    from rich.table import Table

    from bimloc.core.errors import BimlocError
    from bimloc.localizer.explain import explain
    from bimloc.query.open import opened

    if format not in ("table", "json"):
        raise BimlocError(f"unknown format {format!r} (table or json)")
    with opened(store, read_only=True) as gs:
        report = explain(gs, run, at)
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
    from bimloc.core.tum import read_tum
    from bimloc.localizer.evaluate import accuracy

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
