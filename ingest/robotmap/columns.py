"""Column footprints: the swept-area profile placed in the storey frame (the paper's way), checked
against the cut of the column's mesh at the cut height; the cut is used where there is no
vertical extrusion to read (breps, tessellations, slanted columns) or where the two disagree.
"""

from __future__ import annotations

import numpy as np
import shapely

AGREEMENT = 0.9  # intersection over union the profile must reach against the mesh cut


def _body_items(entity: object) -> list[object]:
    rep = getattr(entity, "Representation", None)
    if rep is None:
        return []
    reps = list(rep.Representations)
    body = [r for r in reps if r.RepresentationIdentifier == "Body"] or reps
    return list(body[0].Items) if body else []


def _extrusion(item: object) -> tuple[object, np.ndarray] | None:
    """The IfcExtrudedAreaSolid under an item and the matrix (file units) of mapped items above it."""
    import ifcopenshell.util.placement

    m = np.eye(4)
    for _ in range(16):
        if item.is_a("IfcMappedItem"):
            m = m @ np.asarray(ifcopenshell.util.placement.get_mappeditem_transformation(item), dtype=float)
            items = item.MappingSource.MappedRepresentation.Items
            if len(items) != 1:
                return None
            item = items[0]
        elif item.is_a("IfcBooleanResult"):
            item = item.FirstOperand
        elif item.is_a("IfcExtrudedAreaSolid"):
            return item, m
        else:
            return None
    return None


def _profile_polygon(profile: object) -> shapely.Geometry | None:
    import ifcopenshell.geom

    try:
        tri = ifcopenshell.geom.create_shape(ifcopenshell.geom.settings(), profile)
    except Exception:  # ifcopenshell raises RuntimeError or its own types for unsupported profiles
        return None
    v = np.asarray(tri.verts, dtype=float).reshape(-1, 3)[:, :2]
    f = np.asarray(tri.faces, dtype=np.int64).reshape(-1, 3)
    if len(f):
        tris = shapely.polygons(v[f])
        return shapely.union_all(tris[shapely.area(tris) > 0], grid_size=1e-7)
    e = np.asarray(tri.edges, dtype=np.int64).reshape(-1, 2)  # polygonal profiles come as a wire
    if not len(e):
        return None
    return shapely.union_all(shapely.get_parts(shapely.polygonize(shapely.linestrings(v[e]))))


def profile_footprint(
    entity: object, object_matrix: np.ndarray, world_to_frame: np.ndarray, unit_scale: float
) -> shapely.Polygon | shapely.MultiPolygon | None:
    """The column's profile in the storey frame, or None where it has no single vertical
    extrusion. ``object_matrix`` is the column's placement in metres."""
    import ifcopenshell.util.placement

    items = _body_items(entity)
    if len(items) != 1:
        return None
    found = _extrusion(items[0])
    if found is None:
        return None
    solid, mapped = found
    position = np.eye(4)
    if solid.Position is not None:
        position = np.asarray(ifcopenshell.util.placement.get_axis2placement(solid.Position), dtype=float)
    chain = mapped @ position  # file units
    chain[:3, 3] *= unit_scale
    to_frame = world_to_frame @ object_matrix @ chain
    direction = to_frame[:3, :3] @ np.asarray(solid.ExtrudedDirection.DirectionRatios, dtype=float)
    if abs(direction[2]) < 0.999 * np.linalg.norm(direction):
        return None  # slanted: the profile is not the footprint
    poly = _profile_polygon(solid.SweptArea)
    if poly is None or poly.is_empty:
        return None
    pts = shapely.get_coordinates(poly)
    moved = np.c_[pts, np.zeros(len(pts)), np.ones(len(pts))] @ to_frame.T
    return shapely.set_coordinates(poly, moved[:, :2])


def footprint(
    profile: shapely.Geometry | None, cut: shapely.MultiPolygon
) -> tuple[shapely.Polygon | None, str]:
    """(footprint polygon, "profile" | "section"): the profile where it matches the cut."""
    if profile is not None and not cut.is_empty:
        union = shapely.union(profile, cut).area
        if union > 0 and shapely.intersection(profile, cut).area / union >= AGREEMENT:
            poly = _largest(profile)
            if poly is not None:
                return poly, "profile"
    return _largest(cut), "section"


def _largest(geom: shapely.Geometry) -> shapely.Polygon | None:
    """One polygon per column (a WKT POLYGON): the largest part, valid."""
    geom = shapely.make_valid(geom)
    parts = [p for p in shapely.get_parts(geom) if isinstance(p, shapely.Polygon) and not p.is_empty]
    return max(parts, key=lambda p: p.area) if parts else None
