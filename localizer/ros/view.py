"""A headless picture of an output bag, drawn from the bag's own messages (read back with
rosbags), as rviz or Foxglove would show them from above: the map MarkerArray, the Path, every
``every``-th detection's associations, the flagged walls with their labels, and the last scan
placed by the last pose and the laser mount from ``/tf_static``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bimloc.core.bag import BagReplay
from bimloc.localizer.ros.outputs import TOPICS


def read_outputs(bag: str | Path) -> dict[str, list]:
    """Every message of the localizer's topics (and the scans), by stream, in time order."""
    from rosbags.highlevel import AnyReader

    by_topic = {topic: k for k, (topic, _) in TOPICS.items()}
    out: dict[str, list] = {k: [] for k in TOPICS}
    out["scan"] = []
    with AnyReader([Path(bag)]) as r:
        for conn, _t, raw in r.messages():
            key = by_topic.get(conn.topic, "scan" if conn.msgtype == "sensor_msgs/msg/LaserScan" else None)
            if key is not None:
                out[key].append(r.deserialize(raw, conn.msgtype))
    return out


def _draw_markers(ax, array, **over) -> None:
    for mk in array.markers:
        if mk.action == 3 or not len(mk.points):
            continue
        pts = np.array([[p.x, p.y] for p in mk.points])
        c = over.get("color", (mk.color.r, mk.color.g, mk.color.b, mk.color.a))
        if mk.type == 5:  # LINE_LIST
            segs = pts.reshape(-1, 2, 2)
            for s in segs:
                ax.plot(s[:, 0], s[:, 1], color=c, lw=over.get("lw", 1.0 + 10 * mk.scale.x))
        elif mk.type == 7:  # SPHERE_LIST
            ax.plot(pts[:, 0], pts[:, 1], ".", color=c, ms=over.get("ms", 3))


def render_bag(bag: str | Path, png: str | Path, every: int = 25) -> Path:
    """A PNG of what a run's output bag holds (the map markers, every ``every``-th association
    and the path), to look at a run without RViz."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    msgs = read_outputs(bag)
    fig, ax = plt.subplots(figsize=(12, 8), dpi=110)
    for arr in msgs["map"][-1:]:
        _draw_markers(ax, arr)
    for arr in msgs["associations"][::every]:
        _draw_markers(ax, arr)
    if msgs["path"]:
        p = np.array([[q.pose.position.x, q.pose.position.y] for q in msgs["path"][-1].poses])
        ax.plot(p[:, 0], p[:, 1], "-", color="#d62728", lw=1.2, label="/bimloc/path")
    for arr in msgs["flagged"][-1:]:
        _draw_markers(ax, arr)
        for mk in arr.markers:
            if mk.type == 9:
                ax.text(mk.pose.position.x, mk.pose.position.y, mk.text, color="#c00", fontsize=8)
    if msgs["pose"] and msgs["scan"]:
        _draw_last_scan(ax, bag, msgs)
    ax.set_aspect("equal")
    ax.set_title(f"{Path(bag).name}: map, path, associations (green map / orange scan), flagged walls (red)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return Path(png)


def _draw_last_scan(ax, bag: str | Path, msgs: dict[str, list]) -> None:
    from bimloc.core import se2
    from bimloc.localizer.extract import scan_points

    last, scan = msgs["pose"][-1].pose.pose, msgs["scan"][-1]
    yaw = 2 * np.arctan2(last.orientation.z, last.orientation.w)
    pose = np.array([last.position.x, last.position.y, yaw])
    with BagReplay(bag) as b:
        s = b.sensor
    r = np.asarray(scan.ranges, float)
    angles = scan.angle_min + scan.angle_increment * np.arange(len(r))
    pts = se2.from_frame(pose, scan_points(r, angles, s.mount, s.range_min, s.range_max))
    ax.plot(pts[:, 0], pts[:, 1], ".", ms=1.5, color="#ff7f0e", label="last /scan")
