"""``bimloc live`` and ``bimloc play``: options parsed here, the work in
:func:`bimloc.localizer.ros.session.run_live` and :func:`bimloc.localizer.ros.player.play`."""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    app.command("live")(live)
    app.command("play")(play)


def play(
    bag: Annotated[Path, typer.Argument(help="ROS1 .bag, ROS2 bag directory (sqlite3 or mcap)")],
    connect: Annotated[list[str], typer.Option(help="Zenoh endpoint to connect to (loopback only)")],
    topic: Annotated[
        list[str] | None, typer.Option(help="topics to play (default: /scan /odom /tf_static)")
    ] = None,
    domain_id: Annotated[
        int | None, typer.Option(help="ROS domain id (default: $ROS_DOMAIN_ID or 0)")
    ] = None,
    rate: Annotated[float, typer.Option(help="playback speed (1 = real time)")] = 1.0,
) -> None:
    """Play a bag onto ROS 2 over Zenoh in real time (rmw_zenoh's format), e.g. for bimloc live."""
    from bimloc.localizer.ros.player import play as play_bag
    from bimloc.localizer.ros.session import domain_id as ros_domain

    topics = tuple(topic or ("/scan", "/odom", "/tf_static"))
    seconds = play_bag(bag, list(connect), topics, domain=ros_domain(domain_id), rate=rate)
    typer.echo(f"played {', '.join(topics)} of {bag} in {seconds:.1f} s", err=True)


def live(
    store: Annotated[
        str, typer.Option(help="store directory (from bimloc ingest), or http(s):// endpoint URL")
    ],
    storey: Annotated[str, typer.Option(help="storey name or IRI")],
    initial_pose: Annotated[
        tuple[float, float, float] | None,
        typer.Option(help="X Y YAW in the storey frame (m, rad); else the first /initialpose"),
    ] = None,
    run_id: Annotated[str | None, typer.Option(help="name of the run graph (default: live + time)")] = None,
    config: Annotated[Path | None, typer.Option(help="localizer settings (TOML)")] = None,
    domain_id: Annotated[
        int | None, typer.Option(help="ROS domain id (default: $ROS_DOMAIN_ID or 0)")
    ] = None,
    listen: Annotated[
        list[str] | None, typer.Option(help="Zenoh endpoint to listen on (loopback only)")
    ] = None,
    connect: Annotated[
        list[str] | None,
        typer.Option(help="Zenoh endpoint to connect to (default: rmw_zenoh's router; '' for none)"),
    ] = None,
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    tf_static_topic: str = "/tf_static",
    initialpose_topic: str = "/initialpose",
    pose_topic: str = "/bimloc/pose",
    path_topic: str = "/bimloc/path",
    tf_topic: str = "/tf",
    map_topic: str = "/bimloc/map",
    associations_topic: str = "/bimloc/associations",
    flagged_topic: str = "/bimloc/flagged_walls",
    map_frame: str = "map",
    odom_frame: Annotated[str, typer.Option(help="(the odometry's header frame, once it arrives)")] = "odom",
    base_frame: Annotated[
        str, typer.Option(help="(the odometry's child frame, once it arrives)")
    ] = "base_link",
    laser_pose: Annotated[
        tuple[float, float, float] | None,
        typer.Option(help="X Y YAW of the laser on the robot, if not on /tf_static"),
    ] = None,
    laser_upside_down: bool = False,
    trajectory: Annotated[
        Path | None,
        typer.Option(
            help="the pose of every scan (TUM) and its covariance beside it (.cov), in place at exit"
        ),
    ] = None,
    stats: Annotated[Path | None, typer.Option(help="at exit: latency figures (JSON)")] = None,
    warn_after: Annotated[
        float, typer.Option(help="warn when the scan or odometry topic is silent this long (s)")
    ] = 5.0,
    idle_exit: Annotated[
        float | None, typer.Option(help="exit after this many seconds without a scan, once scans came")
    ] = None,
    path_poses: Annotated[
        int, typer.Option(help="the last detections the published Path shows (about 0.15 m apart)")
    ] = 1000,
) -> None:
    """Localize live: ROS 2 over Zenoh (rmw_zenoh's format), no ROS installation needed."""
    from bimloc.core.bag import mount_from_pose
    from bimloc.localizer.config import load_config
    from bimloc.localizer.ros.live import LiveConfig, LiveNode
    from bimloc.localizer.ros.outputs import Frames
    from bimloc.localizer.ros.session import domain_id as ros_domain
    from bimloc.localizer.ros.session import run_live

    topics = {
        "scan": scan_topic, "odom": odom_topic, "tf_static": tf_static_topic, "initialpose": initialpose_topic,
        "pose": pose_topic, "path": path_topic, "tf": tf_topic, "map": map_topic,
        "associations": associations_topic, "flagged": flagged_topic,
    }  # fmt: skip
    lc = LiveConfig(
        domain=ros_domain(domain_id),
        listen=tuple(listen or ("tcp/127.0.0.1:0",)),
        connect=tuple(e for e in (connect if connect is not None else ["tcp/127.0.0.1:7447"]) if e),
        topics=topics,
        frames=Frames(map_frame, odom_frame, base_frame),
        warn_after=warn_after,
        path_poses=path_poses,
    )

    def ready(node: LiveNode) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: node.stop())
        typer.echo(
            f"bimloc live: node /{lc.node_name} on domain {lc.domain}, listening on {', '.join(lc.listen)}, "
            f"connecting to {', '.join(lc.connect) or 'nothing'}; ready",
            err=True,
        )

    run = run_live(
        store, storey, load_config(config), lc,
        initial_pose=initial_pose,
        mount=mount_from_pose(*laser_pose, upside_down=laser_upside_down) if laser_pose else None,
        run_id=run_id, trajectory=trajectory, stats=stats, idle_exit=idle_exit, ready=ready,
        warn=lambda s: typer.echo(f"bimloc: warning: {s}", err=True),
    )  # fmt: skip
    summary = run.summary
    latency = (
        f"; scan arrival -> pose published p50 {summary['latency_ms_p50']:.1f} ms, "
        f"p99 {summary['latency_ms_p99']:.1f} ms"
        if summary["scans"]
        else ""
    )
    typer.echo(f"run {run.run_id}: {summary['scans']} scans, {run.associations} associations{latency}")
