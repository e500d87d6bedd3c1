"""The paper's Fig. 6b / 9 as a PNG: the map, the estimated path, and a grey line from the
robot to every map feature it associated (the explicit data associations)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bimloc.core import se2
from bimloc.query.features import MapFeature


def plot_run(
    path: str | Path, features: list[MapFeature], result, truth: np.ndarray | None = None, every: int = 5
) -> None:
    """A PNG of a replay over the map (storey frame): the estimated path, the ground truth when
    given, and the associations of every ``every``-th detection as lines to what they matched."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12, 8), dpi=110)
    colours = {"wall_face": "#333333", "column": "#1f77b4", "corner": "#9467bd"}
    for f in features:
        g = f.geometry
        style = {
            "color": "#88c" if f.glass else colours[f.kind],
            "lw": 1.0,
            "alpha": 1.0 if f.perceivable else 0.3,
        }
        if f.kind == "wall_face":
            ax.plot(*np.asarray(g.coords).T[:2], **style)
        elif f.kind == "column":
            ax.fill(*np.asarray(g.exterior.coords).T[:2], color=style["color"], alpha=0.6)
        else:
            ax.plot(*g.coords[0][:2], ".", ms=3, color=style["color"])
    for d in result.detections[::every]:
        for a in d.assocs:
            # walls: to the middle of the segment the scan showed, points: to the map point
            target = se2.from_frame(d.pose, a.detected).mean(axis=0) if a.kind == "wall" else a.target
            ax.plot([d.pose[0], target[0]], [d.pose[1], target[1]], color="0.6", lw=0.3, alpha=0.5)
    if truth is not None:
        ax.plot(truth[:, 0], truth[:, 1], color="#2ca02c", lw=1.0, label="ground truth")
    ax.plot(result.poses[:, 0], result.poses[:, 1], color="#d62728", lw=1.0, label="bimloc estimate")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, storey frame)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
