"""A building modelled as IFC walls from a real CARMEN log's corrected map (issue 12, item 6).

No public building here comes with both an IFC and a laser log, so this script models one from
its log. It reads the scans with the log's *corrected* poses (a SLAM result) and traces walls:

1. **Occupancy grid** (``bimloc.mapping.grid``, 5 cm): hits and passes per cell from every beam
   placed with the corrected poses; *static* cells are hit in at least 30 % of their
   observations, so people walking through (hit in a few scans, passed in many) drop out.
2. **Line extraction** (``bimloc.mapping.lines.line_map``): sequential RANSAC over the static
   cells (4 cm band), each line cut into segments where its inliers leave a 0.3 m gap; segments
   shorter than ``min_length`` (furniture, clutter) are dropped.
3. **Axes**: the building's dominant direction is the length-weighted mode of the segments'
   angles modulo 90 degrees; a segment is turned about its midpoint onto the nearer of its two
   axes if its points allow it: within ``atan(4 tolerance / length)`` (two lines that both keep
   the inliers in the RANSAC band differ by at most twice the band at either end) and at most
   ``snap`` (walls of an office building are square to each other, but a long wall a degree or
   two off the axis in the corrected map is traced where the scans put it: turned, its ends
   would leave the scans by centimetres and its direction would turn every pose matched to it
   alone).
4. **Facing**: each segment is a wall *face*; the side whose cells beams passed through more
   often is free space, and the face is oriented with the free side on its right, i.e. the
   wall material on its left (the robot map's convention, ARCHITECTURE.md).
5. **Merge collinear**: faces facing the same way whose lines lie within ``merge_offset`` and
   whose ends are less than ``merge_gap`` apart (shorter than a door) become one face; so do
   faces up to ``hidden_gap`` apart where no beam passed through the gap (a wall hidden behind
   furniture). A gap that beams went through is a door and stays an opening of the model.
6. **Corners**: a face end within ``corner`` of another, non-parallel face's line is moved onto
   it, so walls meet at corners and T-junctions instead of leaving slots.
7. **Thickness**: two faces back to back (opposite facing, 4-35 cm apart behind each other)
   are the two sides of one wall: over their overlap the wall fills the gap between them. Where
   only one side was seen, the wall gets ``thickness`` behind the face.
8. **IFC** (``ifcopenshell.api``): an IFC4 project, site, building and one storey at elevation
   0; every wall an ``IfcWall`` contained in the storey, placed by ``geometry.create_2pt_wall``
   (a local placement along the face, material to its left) with an extruded rectangle body of
   ``height``.

What the model is and is not: walls where the corrected map has long straight static
structure, including cabinets and shelves long enough to pass ``min_length``; no doors,
windows or spaces. Its frame is the corrected log's frame, so a localizer's poses compare
directly with the corrected poses; those are the same SLAM result the map came from, so any
figure against them is *agreement*, not accuracy.

Usage::

    .venv/bin/python benchmarks/carmen_ifc.py [LOG] [-o out/fr079.ifc]

(default LOG: ``../shared/data/slam-benchmark/freiburg-079-corrected.log.gz``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bimloc.mapping.carmen import read_carmen
from bimloc.mapping.config import GridConfig
from bimloc.mapping.grid import OccupancyGrid, beams, build_grid
from bimloc.mapping.lines import line_map
from bimloc.mapping.scans import ScanSequence

DEFAULT_LOG = (
    Path(__file__).resolve().parents[1].parent
    / "shared"
    / "data"
    / "slam-benchmark"
    / ("freiburg-079-corrected.log.gz")
)


@dataclass(frozen=True)
class TraceConfig:
    """How walls are traced from a corrected log (lengths in m, angles in rad)."""

    resolution: float = 0.05  # occupancy grid cell
    max_free: float = 12.0  # free space traced along a beam at most this far
    tolerance: float = 0.04  # RANSAC inlier band around a line
    min_length: float = 0.8  # shortest face kept (shorter: furniture, clutter)
    gap: float = 0.3  # a line is cut where its inliers leave this gap
    snap: float = np.radians(4.0)  # segments at most this close to a dominant axis are turned onto it
    merge_offset: float = 0.06  # collinear faces closer than this across...
    merge_gap: float = 0.3  # ...and this along become one (a door is wider)...
    hidden_gap: float = 3.0  # ...or this, where no beam went through the gap (hidden, not a door)
    corner: float = 0.25  # a face end this close to another face's line is moved onto it
    pair_gap: tuple[float, float] = (0.04, 0.35)  # back-to-back faces this far apart: one wall
    thickness: float = 0.10  # a wall seen from one side only
    height: float = 2.5  # extrusion height of every wall


@dataclass(frozen=True)
class Wall:
    """A wall as ``create_2pt_wall`` takes it: a face from ``p1`` to ``p2`` (storey frame, m),
    the material ``thickness`` m to its left."""

    p1: tuple[float, float]
    p2: tuple[float, float]
    thickness: float


def _angle(seg: np.ndarray) -> np.ndarray:
    return np.arctan2(seg[:, 3] - seg[:, 1], seg[:, 2] - seg[:, 0])


def _length(seg: np.ndarray) -> np.ndarray:
    return np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])


def dominant_axis(seg: np.ndarray) -> float:
    """Length-weighted mode of the segments' angles modulo 90 degrees (1 degree bins, each
    smoothed over its neighbours), in [0, pi/2)."""
    a = np.mod(_angle(seg), np.pi / 2)
    hist, _ = np.histogram(a, bins=90, range=(0, np.pi / 2), weights=_length(seg))
    smooth = hist + np.roll(hist, 1) + np.roll(hist, -1)
    k = int(np.argmax(smooth))
    near = np.abs(((a - (k + 0.5) * np.pi / 180) + np.pi / 4) % (np.pi / 2) - np.pi / 4) < np.pi / 90
    # the mean of the angles in the winning bins (circular modulo 90 degrees)
    w = _length(seg)[near]
    return float(np.mod(np.angle(np.sum(w * np.exp(4j * a[near]))) / 4, np.pi / 2))


def snap(seg: np.ndarray, axis: float, tol: float, band: float) -> np.ndarray:
    """Segments within ``tol`` of ``axis`` (mod 90 degrees), and within the tilt their inliers
    allow (in a ``band`` m either side of the line, ``atan(4 band / length)``), turned onto it
    about their midpoints."""
    out = seg.copy()
    a = _angle(seg)
    dev = ((a - axis) + np.pi / 4) % (np.pi / 2) - np.pi / 4
    allowed = np.minimum(tol, np.arctan2(4 * band, _length(seg)))
    for i in np.flatnonzero(np.abs(dev) <= allowed):
        m, half = (seg[i, :2] + seg[i, 2:]) / 2, _length(seg[i : i + 1])[0] / 2
        t = a[i] - dev[i]
        d = half * np.array([np.cos(t), np.sin(t)])
        out[i] = np.concatenate([m - d, m + d])
    return out


def orient(seg: np.ndarray, grid: OccupancyGrid, probe: float = 0.1) -> np.ndarray:
    """Each face with its free side (more beams passed there) on its right."""
    out = seg.copy()
    for i, s in enumerate(seg):
        p, q = s[:2], s[2:]
        u = (q - p) / max(np.linalg.norm(q - p), 1e-9)
        left = np.array([-u[1], u[0]])
        t = np.linspace(0.1, 0.9, 9)[:, None]
        pts = p + t * (q - p)
        free_left = grid.lookup(grid.passes, pts + probe * left).sum()
        free_right = grid.lookup(grid.passes, pts - probe * left).sum()
        if free_left > free_right:
            out[i] = np.concatenate([q, p])
    return out


def _frame(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    p = s[:2]
    u = (s[2:] - p) / max(np.linalg.norm(s[2:] - p), 1e-9)
    return p, u, np.array([-u[1], u[0]]), float(np.linalg.norm(s[2:] - p))


def unseen(grid: OccupancyGrid, a: np.ndarray, b: np.ndarray, step: float = 0.05) -> bool:
    """Whether no beam passed through the line from ``a`` to ``b``: a gap in a wall that was
    hidden (furniture in front of it), unlike a door, which beams went through."""
    n = max(int(np.linalg.norm(b - a) / step), 1)
    pts = a + (np.arange(n) + 0.5)[:, None] / n * (b - a)
    return bool(np.mean(grid.lookup(grid.passes, pts) < 2) >= 0.8)


def merge_collinear(
    seg: np.ndarray, grid: OccupancyGrid, offset: float, gap: float, hidden_gap: float,
    angle: float = np.radians(2.0),
) -> np.ndarray:  # fmt: skip
    """Faces facing the same way on one line (within ``offset``) whose ends are less than
    ``gap`` apart, or less than ``hidden_gap`` where no beam went through the gap (:func:`unseen`),
    merged into one face (line: the length-weighted mean offset) until none is left."""
    faces = [s.copy() for s in seg]
    merged = True
    while merged:
        merged = False
        for i in range(len(faces)):
            p, u, n, li = _frame(faces[i])
            for j in range(i + 1, len(faces)):
                q0, v, _, lj = _frame(faces[j])
                if (
                    u @ v < np.cos(angle)
                    or abs((q0 - p) @ n) > offset
                    or abs((faces[j][2:] - p) @ n) > offset
                ):
                    continue
                tj = sorted(((q0 - p) @ u, (faces[j][2:] - p) @ u))
                if tj[0] > li + hidden_gap or tj[1] < -hidden_gap:
                    continue
                if tj[0] > li + gap and not unseen(grid, p + li * u, p + tj[0] * u):
                    continue
                if tj[1] < -gap and not unseen(grid, p + tj[1] * u, p):
                    continue
                off = lj * ((q0 - p) @ n + (faces[j][2:] - p) @ n) / 2 / (li + lj)  # face i's own offset is 0
                lo, hi = min(0.0, tj[0]), max(li, tj[1])
                base = p + off * n
                faces[i] = np.concatenate([base + lo * u, base + hi * u])
                del faces[j]
                merged = True
                break
            if merged:
                break
    return np.array(faces) if faces else np.zeros((0, 4))


def join_corners(seg: np.ndarray, reach: float) -> np.ndarray:
    """Each face end within ``reach`` of where another, non-parallel face's line crosses its own
    (and that crossing within ``reach`` of the other face's extent) moved onto the crossing."""
    out = seg.copy()
    for i in range(len(seg)):
        p, u, _, _li = _frame(seg[i])
        for end in (0, 1):
            e = seg[i, 2 * end : 2 * end + 2]
            best, best_d = None, reach
            for j in range(len(seg)):
                if j == i:
                    continue
                q, v, _, lj = _frame(seg[j])
                den = u[0] * v[1] - u[1] * v[0]
                if abs(den) < 0.5:  # within 30 degrees of parallel: no corner
                    continue
                d = q - p
                t = (d[0] * v[1] - d[1] * v[0]) / den  # crossing along face i
                s = (d[0] * u[1] - d[1] * u[0]) / den  # ... and along face j
                x = p + t * u
                if -reach <= s <= lj + reach and np.linalg.norm(x - e) < best_d:
                    best, best_d = x, float(np.linalg.norm(x - e))
            if best is not None:
                out[i, 2 * end : 2 * end + 2] = best
    return out


def walls_from_faces(faces: np.ndarray, cfg: TraceConfig) -> list[Wall]:
    """One wall per pair of back-to-back faces over their overlap (filling the gap between
    them), one of ``cfg.thickness`` behind each stretch of a face seen from one side only."""
    lo_gap, hi_gap = cfg.pair_gap
    frames = [_frame(f) for f in faces]
    out: list[Wall] = []
    for i, (p, u, n, li) in enumerate(frames):
        covered: list[tuple[float, float]] = []
        for j, (q, v, _, _lj) in enumerate(frames):
            if j == i or u @ v > -np.cos(np.radians(3.0)):
                continue
            d0, d1 = (q - p) @ n, (faces[j][2:] - p) @ n  # j behind i = on i's left (material)
            if not (lo_gap <= d0 <= hi_gap and lo_gap <= d1 <= hi_gap):
                continue
            t = sorted(((q - p) @ u, (faces[j][2:] - p) @ u))
            a, b = max(0.0, t[0]), min(li, t[1])
            if b - a < 0.1:
                continue
            covered.append((a, b))
            if i < j:
                out.append(Wall(tuple(p + a * u), tuple(p + b * u), float((d0 + d1) / 2)))
        t = 0.0
        for a, b in [*sorted(covered), (li, li)]:
            if a - t >= 0.1:
                out.append(Wall(tuple(p + t * u), tuple(p + a * u), cfg.thickness))
            t = max(t, b)
    return out


def trace(seq: ScanSequence, cfg: TraceConfig) -> tuple[np.ndarray, list[Wall]]:
    """Faces (rows ``x0 y0 x1 y1``, material on the left) and walls traced from ``seq``'s scans
    placed with its reference (corrected) poses."""
    if seq.reference is None:
        raise ValueError(f"{seq.source}: the log has no corrected poses to map with")
    grid = build_grid(
        beams(seq, seq.reference, cfg.max_free), GridConfig(resolution=cfg.resolution, max_free=cfg.max_free)
    )
    seg = line_map(grid, tolerance=cfg.tolerance, min_length=cfg.min_length, gap=cfg.gap)
    seg = snap(seg, dominant_axis(seg), cfg.snap, cfg.tolerance)
    seg = orient(seg, grid)
    seg = merge_collinear(seg, grid, cfg.merge_offset, cfg.merge_gap, cfg.hidden_gap)
    seg = join_corners(seg, cfg.corner)
    return seg, walls_from_faces(seg, cfg)


def write_ifc(walls: list[Wall], path: Path, name: str, height: float) -> Path:
    """An IFC4 file with one storey holding ``walls`` as ``IfcWall`` (metres)."""
    import ifcopenshell
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.geometry
    import ifcopenshell.api.project
    import ifcopenshell.api.root
    import ifcopenshell.api.spatial
    import ifcopenshell.api.unit

    f = ifcopenshell.api.project.create_file(version="IFC4")
    project = ifcopenshell.api.root.create_entity(f, ifc_class="IfcProject", name=name)
    ifcopenshell.api.unit.assign_unit(f)  # SI: metres
    model = ifcopenshell.api.context.add_context(f, context_type="Model")
    body = ifcopenshell.api.context.add_context(
        f, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW", parent=model
    )
    site = ifcopenshell.api.root.create_entity(f, ifc_class="IfcSite", name="Site")
    building = ifcopenshell.api.root.create_entity(f, ifc_class="IfcBuilding", name=name)
    storey = ifcopenshell.api.root.create_entity(f, ifc_class="IfcBuildingStorey", name="Ground floor")
    storey.Elevation = 0.0
    ifcopenshell.api.aggregate.assign_object(f, products=[site], relating_object=project)
    ifcopenshell.api.aggregate.assign_object(f, products=[building], relating_object=site)
    ifcopenshell.api.aggregate.assign_object(f, products=[storey], relating_object=building)
    for placed in (site, building, storey):
        ifcopenshell.api.geometry.edit_object_placement(f, product=placed)
    elements = []
    for k, w in enumerate(walls):
        wall = ifcopenshell.api.root.create_entity(f, ifc_class="IfcWall", name=f"Traced wall {k}")
        wall.PredefinedType = "STANDARD"
        rep = ifcopenshell.api.geometry.create_2pt_wall(f, wall, body, w.p1, w.p2, 0.0, height, w.thickness)
        ifcopenshell.api.geometry.assign_representation(f, product=wall, representation=rep)
        elements.append(wall)
    ifcopenshell.api.spatial.assign_container(f, products=elements, relating_structure=storey)
    path.parent.mkdir(parents=True, exist_ok=True)
    f.write(str(path))
    return path


def build(
    log: Path, out: Path, cfg: TraceConfig | None = None
) -> tuple[ScanSequence, np.ndarray, list[Wall]]:
    """Trace ``log`` and write its walls to ``out``; the log, the faces and the walls."""
    cfg = cfg or TraceConfig()
    seq = read_carmen(log)
    faces, walls = trace(seq, cfg)
    write_ifc(walls, out, log.name.split(".")[0], cfg.height)
    return seq, faces, walls


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path, nargs="?", default=DEFAULT_LOG, help="CARMEN log (corrected)")
    ap.add_argument("-o", "--out", type=Path, default=Path("out") / "fr079.ifc")
    args = ap.parse_args(argv)
    if not args.log.exists():
        print(f"skipped: {args.log} is absent (the CARMEN logs live in ../shared/data/slam-benchmark)")
        return
    _seq, faces, walls = build(args.log, args.out)
    length = float(_length(faces).sum()) if len(faces) else 0.0
    print(f"{args.out}: {len(walls)} IfcWall from {len(faces)} faces, {length:.0f} m of face")


if __name__ == "__main__":
    main()
