"""What a comparison tells a BIM engineer, one BCF topic per finding (before any BCF XML).

A finding is a displaced or absent element, or one cluster of unmodelled structure. Its GUID
is a UUID5 of the element's IFC GlobalId (or of the cluster's place), so a later comparison of
the same storey finds the same topic and updates it rather than adding another. Its viewpoint
looks straight down on the finding from above the storey, with everything above the plan cut
clipped away: the plan view, in the IFC model's world coordinates (metres), which is where BCF
viewers place their cameras. Its snapshot is the comparison's own plot, zoomed on the finding.
"""

from __future__ import annotations

import io
import math
import uuid
from dataclasses import dataclass, replace

import numpy as np
import shapely

from bimloc.mapping.pipeline import MapComparison
from bimloc.ontology import slug
from bimloc.query.features import MapFeature
from bimloc.query.georef import StoreyWorld

NAMESPACE = uuid.UUID("6c7b1f0e-2a51-5d0b-9a43-b1c0c0b1f0e5")  # bimloc's BCF topics
TOPIC_TYPES = {
    "displaced": "Displaced element",
    "absent": "Absent element",
    "unmodelled": "Unmodelled structure",
}
CLUSTER_CELL = 0.5  # m: an unmodelled cluster keeps its GUID while its centroid stays in this cell
MARGIN = 2.0  # m of plan around a finding in its view and snapshot
PLAN_CUT_ABOVE = 1.2  # m above the storey frame where the plan view is clipped (at least the map cut)


def element_topic_guid(global_id: str) -> str:
    """The topic of an element's deviation, whatever its status in a given comparison."""
    return str(uuid.uuid5(NAMESPACE, f"element-deviation/{global_id}"))


def cluster_topic_guid(storey: str, centroid: shapely.Point) -> str:
    """A stable GUID for an unmodelled cluster (no GlobalId of its own): its storey and the
    ``CLUSTER_CELL`` its centroid (storey frame, m) falls in, so a re-run updates its topic."""
    cx, cy = round(centroid.x / CLUSTER_CELL), round(centroid.y / CLUSTER_CELL)
    return str(uuid.uuid5(NAMESPACE, f"unmodelled/{storey}/{cx}/{cy}"))


def derived_guid(topic_guid: str, what: str) -> str:
    """GUIDs of a topic's viewpoint or of its comment on one comparison (stable too)."""
    return str(uuid.uuid5(NAMESPACE, f"{topic_guid}/{what}"))


@dataclass(frozen=True)
class Camera:
    """An orthogonal camera looking straight down, in world coordinates (metres)."""

    position: tuple[float, float, float]
    up: tuple[float, float, float]  # the storey's +y in the world, so the view is the plan's
    view_height: float  # m of world shown vertically (BCF ViewToWorldScale)
    clip_z: float  # world z above which the model is clipped away


@dataclass(frozen=True)
class Finding:
    """One BCF topic to write: a displaced or absent element, or an unmodelled cluster."""

    guid: str
    kind: str  # displaced | absent | unmodelled
    title: str
    description: str
    global_ids: tuple[str, ...]  # IFC GlobalIds selected in the viewpoint
    links: tuple[str, ...]  # IRIs: the comparison, the deviation in the graph
    camera: Camera
    bounds: tuple[float, float, float, float]  # storey-frame plan area of the snapshot, m
    snapshot: bytes | None = None  # PNG


@dataclass(frozen=True)
class Judged:
    """An element the comparison judged without a finding (confirmed or unobserved): it only
    updates a topic an earlier comparison opened."""

    guid: str
    status: str
    text: str


def _camera(world: StoreyWorld, bounds: tuple[float, float, float, float]) -> Camera:
    x0, y0, x1, y1 = bounds
    (cx, cy) = world.to_world(np.array([[(x0 + x1) / 2, (y0 + y1) / 2]]))[0]
    clip = world.origin[2] + max(world.cut_height, PLAN_CUT_ABOVE)
    up = (-math.sin(world.yaw), math.cos(world.yaw), 0.0)
    return Camera((float(cx), float(cy), clip + 10.0), up, max(x1 - x0, y1 - y0), clip)


def _bounds(geom: shapely.Geometry) -> tuple[float, float, float, float]:
    """A square around ``geom`` with MARGIN to spare (square: the view's aspect ratio is 1)."""
    x0, y0, x1, y1 = geom.bounds
    cx, cy, half = (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0) / 2 + MARGIN
    return (cx - half, cy - half, cx + half, cy + half)


def _world_offset(world: StoreyWorld, d: np.ndarray) -> np.ndarray:
    c, s = math.cos(world.yaw), math.sin(world.yaw)
    return np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])


def _element_text(e: dict, storey: str, world: StoreyWorld, placed: bool) -> tuple[str, str]:
    cls, gid = e["ifc_class"], e["global_id"]
    if e["status"] == "displaced":
        d = np.array(e["offset_xy_m"])
        w = _world_offset(world, d)
        title = f"Displaced {cls} by {e['offset_m'] * 100:.0f} cm"
        frame = "model world x, y" if placed else "world x, y (storey frame taken as the world)"
        text = (
            f"{cls} {gid} was found {e['offset_m']:.3f} m from where the model has it: offset "
            f"({d[0]:+.3f}, {d[1]:+.3f}) m in the frame of storey {storey}, ({w[0]:+.3f}, {w[1]:+.3f}) m in "
            f"{frame}, turned {math.degrees(e['angle_rad']):+.1f} deg; evidence covers "
            f"{e['coverage']:.0%} of its faces."
        )
    else:
        title = f"Absent {cls}"
        why = f" ({e['reason']})" if e.get("reason") else ""
        text = (
            f"{cls} {gid} is in the model but the SLAM map of the building as built shows free space "
            f"where its faces should be{why}; evidence covers {e['coverage']:.0%} of its faces."
        )
    return title, text


def findings(
    report: dict, mc: MapComparison, features: list[MapFeature], world: StoreyWorld, placed: bool = True
) -> tuple[list[Finding], list[Judged]]:
    """The comparison's findings (topics to write) and the elements judged without one.

    ``report`` is the comparison report (:func:`bimloc.mapping.report.report` plus the
    comparison IRI); ``features`` the storey's map features; ``world`` the storey frame in
    the IFC world (``placed`` False when the map did not record it)."""
    storey, act = report["storey"], report["comparison"]
    source = f" Comparison {act} of recording {report['source']}."
    geoms: dict[str, list[shapely.Geometry]] = {}
    for f in features:
        geoms.setdefault(f.element, []).append(f.geometry)
    found, judged = [], []
    for e in report["elements"]:
        guid = element_topic_guid(e["global_id"])
        if e["status"] not in ("displaced", "absent"):
            judged.append(Judged(guid, e["status"], f"{e['ifc_class']} {e['global_id']} {e['status']}."))
            continue
        geom = shapely.union_all(geoms.get(e["element"], [])) if e["element"] in geoms else None
        if geom is None or geom.is_empty:
            continue  # no geometry on this storey to look at (the map changed since)
        title, text = _element_text(e, storey, world, placed)
        bounds = _bounds(geom)
        dev = f"{act}/deviation/{slug(e['global_id'])}"
        found.append(
            Finding(
                guid,
                e["status"],
                title,
                text + source,
                (e["global_id"],),
                (act, dev),
                _camera(world, bounds),
                bounds,
            )
        )
    for k, u in enumerate(mc.comparison.unmodelled):
        c = u.centroid
        bounds = _bounds(u)
        text = (
            f"Structure in the SLAM map that no model element explains: {u.area:.2f} m2 around "
            f"({c.x:.2f}, {c.y:.2f}) m in the frame of storey {storey}."
        )
        found.append(
            Finding(
                cluster_topic_guid(storey, c),
                "unmodelled",
                f"Unmodelled structure, {u.area:.1f} m2",
                text + source,
                (),
                (act, f"{act}/unmodelled/{k}"),
                _camera(world, bounds),
                bounds,
            )
        )
    return found, judged


def with_snapshots(found: list[Finding], mc: MapComparison, features: list[MapFeature]) -> list[Finding]:
    """Each finding with a PNG of the comparison's plot around it, the finding outlined. One
    figure is drawn once and re-framed per finding."""
    if not found:
        return found
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bimloc.mapping.plot import draw

    by_gid: dict[str, list[shapely.Geometry]] = {}
    for f in features:
        by_gid.setdefault(f.global_id, []).append(f.geometry)
    fig, ax = plt.subplots(figsize=(6, 6))
    draw(ax, mc, features)
    ax.legend(loc="lower left", fontsize=6, framealpha=0.6)
    out = []
    for f in found:
        x0, y0, x1, y1 = f.bounds
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_title(f.title, fontsize=10)
        marks = [
            ax.plot(*shapely.get_coordinates(_outline(g)).T, color="black", lw=1, ls=":")[0]
            for gid in f.global_ids
            for g in by_gid.get(gid, [])
        ]
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        for m in marks:
            m.remove()
        out.append(replace(f, snapshot=buf.getvalue()))
    plt.close(fig)
    return out


def _outline(g: shapely.Geometry) -> shapely.Geometry:
    return g.exterior if isinstance(g, shapely.Polygon) else g
