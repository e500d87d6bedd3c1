"""Checks of a robot map against its IFC model, shared by the example-building and real-model
tests. Placement chains are resolved here by hand (numpy over IfcLocalPlacement /
IfcAxis2Placement3D), independently of ifcopenshell.util.placement which the map itself uses."""

from __future__ import annotations

import numpy as np
import shapely

from bimloc.ingest.robotmap import StoreyMap
from bimloc.ingest.robotmap.elements import axis_points
from bimloc.ingest.robotmap.walls import wall_axis


def _a2p(a2p: object, scale: float) -> np.ndarray:
    m = np.eye(4)
    loc = list(a2p.Location.Coordinates) + [0.0] * (3 - len(a2p.Location.Coordinates))
    z = np.array(a2p.Axis.DirectionRatios if getattr(a2p, "Axis", None) else (0, 0, 1), dtype=float)
    x = np.array(a2p.RefDirection.DirectionRatios if a2p.RefDirection else (1, 0, 0), dtype=float)
    if len(x) == 2:
        x = np.r_[x, 0.0]
    z /= np.linalg.norm(z)
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, np.cross(z, x), z
    m[:3, 3] = np.array(loc, dtype=float) * scale
    return m


def placement_by_hand(placement: object | None, scale: float) -> np.ndarray:
    """Absolute matrix (metres) of an IfcLocalPlacement chain."""
    if placement is None:
        return np.eye(4)
    return placement_by_hand(placement.PlacementRelTo, scale) @ _a2p(placement.RelativePlacement, scale)


def axis_by_hand(wall: object, storey_matrix: np.ndarray, scale: float) -> np.ndarray | None:
    """The first and last point of a wall's axis in the storey frame, (2, 2), with the placement
    chain resolved by hand (the points themselves are read as the map reads them)."""
    pts = axis_points(wall)
    if pts is None:
        return None
    local = np.array([[p[0] * scale, p[1] * scale, 0.0, 1.0] for p in (pts[0], pts[-1])])
    m = np.linalg.inv(storey_matrix) @ placement_by_hand(wall.ObjectPlacement, scale)
    return (local @ m.T)[:, :2]


def summed(reports: list[tuple[int, int, list[str]]]) -> tuple[int, int, list[str]]:
    """Per-storey (checked, good, problems) reports added up for a model."""
    return sum(r[0] for r in reports), sum(r[1] for r in reports), [p for r in reports for p in r[2]]


def faces_of(sm: StoreyMap, element_index: int) -> list[shapely.LineString]:
    return [shapely.LineString(f.coords) for f in sm.faces if f.owner == element_index]


def sides(sm: StoreyMap, element_index: int, axis: shapely.LineString) -> dict[int, list[float]]:
    """Signed perpendicular offsets of the wall's face midpoints from its axis, by side (+1/-1)."""
    a, b = np.asarray(axis.coords)[[0, -1]]
    d = (b - a) / np.linalg.norm(b - a)
    out: dict[int, list[float]] = {1: [], -1: []}
    for line in faces_of(sm, element_index):
        mid = np.asarray(line.interpolate(0.5, normalized=True).coords)[0] - a
        off = float(d[0] * mid[1] - d[1] * mid[0])
        out[1 if off > 0 else -1].append(off)
    return out


def _rect_short_side(poly: shapely.Polygon) -> float | None:
    """The short side of a polygon that is a long thin rectangle, else None."""
    rect = shapely.minimum_rotated_rectangle(poly)
    if poly.area < 0.97 * rect.area:
        return None
    c = np.asarray(rect.exterior.coords)
    short, long_ = sorted([np.linalg.norm(c[1] - c[0]), np.linalg.norm(c[2] - c[1])])
    return short if long_ >= 2 * short else None


def straight_walls(sm: StoreyMap) -> list[tuple[int, shapely.LineString, float]]:
    """(element index, axis, thickness) of walls whose cut is one or more rectangles of one
    thickness (pieces between doors), for which "two faces a thickness apart" is well defined."""
    out = []
    for o in sm.outlines:
        if not o.is_wall:
            continue
        shorts = [_rect_short_side(p) for p in o.polygon.geoms]
        if None in shorts or max(shorts) - min(shorts) > 0.01:
            continue
        # the centreline, not the Axis: authoring tools put the axis on a face as often as not
        out.append((o.index, wall_axis(o.polygon), float(np.median(shorts))))
    return out


def two_sided_report(sm: StoreyMap) -> tuple[int, int, list[str]]:
    """(walls checked, walls with faces on both sides a thickness apart, problems)."""
    checked, good, problems = 0, 0, []
    for i, axis, thickness in straight_walls(sm):
        s = sides(sm, i, axis)
        if not s[1] and not s[-1]:
            continue  # hidden entirely (inside other walls): nothing to see
        checked += 1
        if s[1] and s[-1]:
            apart = np.median(s[1]) - np.median(s[-1])
            if abs(apart - thickness) < 0.03:
                good += 1
                continue
            problems.append(f"{sm.iris[i]}: faces {apart:.3f} m apart, wall {thickness:.3f} m thick")
        else:
            problems.append(f"{sm.iris[i]}: faces on one side only")
    return checked, good, problems


def check_corners(sm: StoreyMap) -> None:
    """Every corner joins 2+ walls, ends one face and starts another of a different wall, and
    those faces end exactly at it."""
    starts: dict[int, list[int]] = {}
    ends: dict[int, list[int]] = {}
    for f in sm.faces:
        if f.start is not None:
            starts.setdefault(f.start, []).append(f.owner)
            assert np.allclose(f.coords[0], sm.corners[f.start].point, atol=1e-3)
        if f.end is not None:
            ends.setdefault(f.end, []).append(f.owner)
            assert np.allclose(f.coords[-1], sm.corners[f.end].point, atol=1e-3)
    for k, c in enumerate(sm.corners):
        assert len(c.owners) >= 2, c
        assert k in starts and k in ends, f"corner {k} of {sm.storey.label} is not shared by faces"
        assert set(starts[k]) | set(ends[k]) <= set(c.owners)
        assert len(set(starts[k]) | set(ends[k])) >= 2


def check_columns(sm: StoreyMap) -> None:
    for col in sm.columns:
        p = col.polygon
        assert isinstance(p, shapely.Polygon) and p.is_valid and not p.is_empty, sm.iris[col.element]
        ring = np.asarray(p.exterior.coords)
        assert np.array_equal(ring[0], ring[-1]) and len(ring) >= 4
        assert p.area > 1e-4


def host_wall(door: object) -> object | None:
    for fills in door.FillsVoids or ():
        for voids in fills.RelatingOpeningElement.VoidsElements or ():
            return voids.RelatingBuildingElement
    return None


def _opening_mesh(opening: object) -> tuple[np.ndarray, np.ndarray] | None:
    """World-coordinate mesh (metres) of an opening; where ifcopenshell cannot mesh the product
    (House_Renga's openings have derived attributes it trips over), its body items are meshed
    and placed by hand."""
    import ifcopenshell.geom
    import ifcopenshell.util.unit

    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    try:
        shape = ifcopenshell.geom.create_shape(settings, opening)
        return np.asarray(shape.geometry.verts).reshape(-1, 3), np.asarray(shape.geometry.faces).reshape(
            -1, 3
        )
    except RuntimeError:
        pass
    scale = ifcopenshell.util.unit.calculate_unit_scale(opening.file)
    m = placement_by_hand(opening.ObjectPlacement, scale)
    verts, faces = [], []
    for rep in opening.Representation.Representations:
        for item in rep.Items:
            g = ifcopenshell.geom.create_shape(ifcopenshell.geom.settings(), item)
            v = np.asarray(g.verts).reshape(-1, 3)
            faces.append(np.asarray(g.faces).reshape(-1, 3) + sum(len(x) for x in verts))
            verts.append(v @ m[:3, :3].T + m[:3, 3])
    return (np.concatenate(verts), np.concatenate(faces)) if verts else None


def opening_cut(door: object, sm: StoreyMap) -> shapely.Geometry | None:
    """The door's opening cut at the map's cut height, in the storey frame (None if the opening
    does not reach that height)."""
    from bimloc.ingest.robotmap.mesh import Mesh, section

    mesh = _opening_mesh(door.FillsVoids[0].RelatingOpeningElement)
    if mesh is None:
        return None
    cut = section(Mesh(*mesh), sm.storey.world_to_frame, sm.cut_height)
    return None if cut.is_empty else cut


def door_gap_report(sm: StoreyMap, doors: list[object]) -> tuple[int, int, list[str]]:
    """(doors checked, doors whose host wall faces have a gap there, problems): no face of the
    host wall runs through the opening, and face ends flank it (had the opening not been cut,
    a face would run straight through)."""
    index = {e.entity.id(): i for i, e in enumerate(sm.elements)}
    checked, good, problems = 0, 0, []
    for door in doors:
        wall = host_wall(door)
        if wall is None or wall.id() not in index:
            continue
        faces = faces_of(sm, index[wall.id()])
        if not faces:
            continue
        cut = opening_cut(door, sm)
        if cut is None:
            continue
        checked += 1
        inner = cut.buffer(-0.02)
        through = sum(shapely.intersection(f, inner).length for f in faces)
        ends = [shapely.Point(c) for f in faces for c in (f.coords[0], f.coords[-1])]
        # the faces stop beside the opening (within 1 m: an adjoining opening may widen the gap)
        flank = sum(cut.distance(p) < 1.0 for p in ends)
        if through < 0.01 and flank >= 2:
            good += 1
        else:
            problems.append(
                f"door #{door.id()} in {sm.iris[index[wall.id()]]}: {through:.2f} m of face through it, "
                f"{flank} face ends beside it"
            )
    return checked, good, problems
