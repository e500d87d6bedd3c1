"""``bimloc localize ... --out-bag run.mcap``: the run as a bag that Foxglove and rviz open.

The input's scans, odometry and tf go in unchanged in content (converted to the output's
typestore, so a ROS 1 input can give an mcap output), beside the localizer's messages from
:class:`~bimloc.localizer.ros.outputs.RosOutputs`: the pose with covariance of every scan,
``map -> odom``, the Path, the MarkerArrays of the map, of each detection's associations and of
the walls that do not fit. A flagged wall appears at the stamp of the keyframe whose final
estimate flagged it (offline, every keyframe's estimate is final).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bimloc.core.bag import ODOM_TYPE, SCAN_TYPE, TF_TYPE, BagReplay
from bimloc.core.errors import BimlocError
from bimloc.core.rosbag import FORMATS, Messages, ns, typestore, write_bag
from bimloc.localizer.horizon import Keyframe
from bimloc.localizer.replay import ReplayResult
from bimloc.localizer.ros.outputs import LATCHED, TOPICS, Frames, RosOutputs
from bimloc.query.features import MapFeature


def _input_messages(bag: Path, topics: dict[str, str], m: Messages) -> tuple[list, dict[str, str], str]:
    """(stream, ns, message) of the input ``topics`` (topic -> the one type the run read there;
    a publisher of another type on the same topic is left out, as the replay left it out) in the
    output's typestore, their types, and the odometry frame named by the first odometry message."""
    from rosbags.highlevel import AnyReader

    items, odom_frame = [], "odom"
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if topics.get(c.topic) == c.msgtype]
        types = {c.topic: c.msgtype for c in conns}
        for conn, t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == ODOM_TYPE and odom_frame == "odom" and msg.header.frame_id:
                odom_frame = msg.header.frame_id.lstrip("/")
            items.append((f"in:{conn.topic}", t, m.convert(msg, conn.msgtype)))
    return items, types, odom_frame


def write_run_bag(
    out: str | Path,
    fmt: str,
    bag: BagReplay,
    result: ReplayResult,
    features: list[MapFeature],
    keyframes: list[Keyframe],
    *,
    covariances: np.ndarray | None = None,
    offset_flag: float = 0.05,
    map_frame: str = "map",
    overwrite: bool = True,
) -> Path:
    """Write the run of ``bag`` (its ``result``; ``keyframes`` as they left the horizon;
    ``covariances`` (n, 3, 3) per pose, storey frame, or None where the localizer gives none)
    as a ``fmt`` bag (``mcap``, ``ros2-sqlite3`` or ``ros1``) at ``out``.

    ``bag`` is the replay the run came from (open or closed): its odometry track and base frame
    are reused rather than read again, so the input's warnings are said once and a mount given
    by hand (no /tf_static in the input) is not asked of the bag a second time. Its file is
    read once more, raw, for the messages copied across."""
    if fmt not in FORMATS:
        raise BimlocError(f"unknown bag format {fmt!r} (use one of {', '.join(FORMATS)})")
    ts = typestore(fmt)
    m = Messages(ts, fmt == "ros1")
    copied = {bag.scan_topic: SCAN_TYPE, bag.odom_topic: ODOM_TYPE, "/tf": TF_TYPE, "/tf_static": TF_TYPE}
    items, types, odom_frame = _input_messages(bag.path, copied, m)
    frames = Frames(map_frame, odom_frame, bag.base_frame.lstrip("/"))
    odom = np.array([bag.odom_at(t) for t in result.times])
    ros = RosOutputs(m, features, frames, offset_flag)
    ours: list[tuple[str, int, Any]] = []
    if len(result.times):
        ours.append(("map", ns(result.times[0]), ros.map_markers(ns(result.times[0]))))
    by_scan = {d.scan: d for d in result.detections}
    pending = sorted(keyframes, key=lambda k: k.stamp)
    k = 0
    for i, t in enumerate(result.times):
        while k < len(pending) and pending[k].stamp <= t:
            ros.keyframe_done(pending[k])
            k += 1
        cov = covariances[i] if covariances is not None else None
        ours += ros.scan(float(t), result.poses[i], cov, odom[i], by_scan.get(i))
    if len(result.times):
        ours += ros.finish(float(result.times[-1]), result.poses[-1])
    topics = {f"in:{t}": (t, types[t]) for t in types}
    # /tf from the input (odom -> base) and ours (map -> odom) share one connection
    topics.update({k: v for k, v in TOPICS.items() if not (k == "tf" and "/tf" in types)})
    stream = {"tf": "in:/tf"} if "/tf" in types else {}
    merged = items + [(stream.get(s, s), t, msg) for s, t, msg in ours]
    latched = (*LATCHED, "in:/tf_static")
    return write_bag(out, fmt, ts, topics, merged, latched=latched, callerid="/bimloc", overwrite=overwrite)
