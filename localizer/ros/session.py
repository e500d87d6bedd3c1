"""One ``bimloc live`` session as a library call: open the store, run a
:class:`~bimloc.localizer.ros.live.LiveNode` against the storey's map until it stops, record
the run graph, and write the trajectory and latency figures asked for.

The caller owns the process: :func:`run_live` hands it the node once it is listening
(``ready``), so a command line can hook its signals to :meth:`LiveNode.stop` and say so.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from bimloc.core.errors import BimlocError
from bimloc.core.files import write_atomic
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.ros.live import LiveConfig, LiveNode


@dataclasses.dataclass(frozen=True)
class LiveRun:
    """What a live session leaves behind, for the CLI to report (the run graph holds the rest)."""

    run_id: str
    summary: dict  # LiveStats.summary() with the poses and associations written
    associations: int


def domain_id(given: int | None = None) -> int:
    """The ROS domain: ``given``, else ``$ROS_DOMAIN_ID``, else 0 (as ROS 2 itself chooses)."""
    return given if given is not None else int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)


def run_live(
    store: str,
    storey: str,
    cfg: LocalizerConfig,
    lc: LiveConfig,
    *,
    initial_pose: tuple[float, float, float] | None = None,
    mount: np.ndarray | None = None,
    run_id: str | None = None,
    trajectory: Path | None = None,
    stats: Path | None = None,
    idle_exit: float | None = None,
    ready: Callable[[LiveNode], None] | None = None,
    warn: Callable[[str], None] = print,
) -> LiveRun:
    """Localize live on ``lc``'s topics against ``storey`` in ``store`` until the node stops
    (``node.stop()``, or ``idle_exit`` s without a scan once scans came).

    ``initial_pose`` is x, y (m), yaw (rad) in the storey frame (None: the first
    ``/initialpose``); ``mount`` the base_link -> laser transform if not on ``/tf_static``.
    ``trajectory`` gets every scan's pose (TUM) and covariance (``.cov``), written as the run
    goes and in place at the end, and ``stats`` the latency figures (JSON) at the end."""
    from bimloc.localizer.covariance import TrajectoryStream
    from bimloc.localizer.writeback import RunWriter
    from bimloc.query import map as qmap
    from bimloc.query.open import open_store

    try:
        import zenoh  # noqa: F401
    except ModuleNotFoundError:
        raise BimlocError("bimloc live needs eclipse-zenoh: pip install 'bimloc[live]'") from None
    gs = open_store(store)
    try:
        storey_iri = qmap.resolve_storey(gs, storey)
        rid = run_id or f"live-{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%S')}"
        source_iri = f"urn:bimloc:zenoh:{lc.domain}:{lc.topic('scan').strip('/')}"
        writer = RunWriter(gs, rid, source_iri, storey_iri, dataclasses.asdict(cfg))

        from bimloc.query.follow import follow

        # the storey's map held here, following the graph's changes (switches, re-ingests)
        source, follower = follow(gs, storey_iri, "lidar2d")

        out = TrajectoryStream(trajectory) if trajectory else None
        node = LiveNode(
            source, qmap.storey_features(gs, storey_iri), qmap.min_face_length(gs, storey_iri), cfg, lc,
            initial_pose=np.array(initial_pose) if initial_pose else None, mount=mount,
            on_keyframe_done=writer.keyframe, on_pose=out.add if out else None, warn=warn,
        )  # fmt: skip
        try:
            node.open()
            if ready:
                ready(node)
            node.spin(idle_exit)
        finally:
            node.close()
            if out is not None:
                out.close()
            if follower is not None:
                follower.stop()
        summary = {**node.stats.summary(), "poses": node.stats.scans, "associations": writer.count}
        writer.finish(summary)
    finally:
        gs.close()
    if stats:
        write_atomic(stats, json.dumps(node.stats.summary(), indent=1))
    return LiveRun(rid, summary, writer.count)
