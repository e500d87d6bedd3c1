"""BIM map over the SLAM occupancy grid, each element coloured by its status."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from bimloc.mapping.pipeline import MapComparison
from bimloc.query.features import MapFeature

COLOURS = {"confirmed": "tab:green", "displaced": "tab:orange", "absent": "tab:red", "unobserved": "0.6"}


def plot(mc: MapComparison, features: list[MapFeature], out: str | Path) -> None:
    """A PNG of a comparison: the model's elements coloured by verdict over the aligned SLAM map
    (:func:`draw`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 8))
    draw(ax, mc, features)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def draw(ax, mc: MapComparison, features: list[MapFeature]) -> None:
    """The comparison on ``ax`` (storey frame, metres): the SLAM grid, each element in its
    status colour (displaced ones also where they were found), unmodelled areas, the SLAM line
    map and the trajectory. Shared by the overview plot and the BCF snapshots."""
    g = mc.grid
    occ = np.clip(g.log_odds, -4, 4).T
    ext = (
        g.origin[0],
        g.origin[0] + occ.shape[1] * g.resolution,
        g.origin[1],
        g.origin[1] + occ.shape[0] * g.resolution,
    )
    ax.imshow(-occ, origin="lower", extent=ext, cmap="gray", vmin=-4, vmax=4, interpolation="nearest")
    status = {e.element: e for e in mc.comparison.elements}
    for f in features:
        e = status.get(f.element)
        if e is None:
            continue
        geom = f.geometry.exterior if f.kind == "column" else f.geometry
        xy = shapely.get_coordinates(geom)
        ax.plot(xy[:, 0], xy[:, 1], color=COLOURS[e.status], lw=2)
        if e.status == "displaced":
            moved = xy + e.offset
            ax.plot(moved[:, 0], moved[:, 1], color=COLOURS["displaced"], lw=1, ls="--")
    for u in mc.comparison.unmodelled:
        for p in getattr(u, "geoms", [u]):
            xy = shapely.get_coordinates(p.exterior)
            ax.fill(xy[:, 0], xy[:, 1], color="tab:purple", alpha=0.7)
    for x0, y0, x1, y1 in mc.lines:
        ax.plot([x0, x1], [y0, y1], color="tab:cyan", lw=0.8)
    ax.plot(mc.poses[:, 0], mc.poses[:, 1], color="tab:blue", lw=0.6)
    for s, c in [*COLOURS.items(), ("unmodelled", "tab:purple"), ("SLAM lines", "tab:cyan")]:
        ax.plot([], [], color=c, lw=3, label=s)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, storey frame)")
    ax.set_ylabel("y (m)")
