"""Element meshes and their horizontal sections.

Meshing goes through ``ifcopenshell.geom.iterator`` (world coordinates, metres, openings
already cut, several threads), which is what makes door gaps appear in the map for free. A
section is the planar cut of a mesh at a height, as shapely polygons in the storey frame.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import shapely


@dataclass(frozen=True, slots=True)
class Mesh:
    """A triangle mesh in world coordinates (metres)."""

    verts: np.ndarray  # (n, 3) float
    faces: np.ndarray  # (m, 3) int


def mesh_products(
    ifc_file: object,
    products: Iterable[object],
    threads: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[int, Mesh]:
    """Meshes by STEP id of ``products`` (those with a body); products that fail are absent."""
    import ifcopenshell.geom

    products = list(products)
    if not products:
        return {}
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    settings.set("weld-vertices", True)
    settings.set("context-identifiers", ["Body", "Facetation"])
    n = threads or max(1, min(4, os.cpu_count() or 1))
    it = ifcopenshell.geom.iterator(settings, ifc_file, n, include=products)
    out: dict[int, Mesh] = {}
    if not it.initialize():
        return out
    while True:
        shape = it.get()
        geo = shape.geometry
        verts = np.asarray(geo.verts, dtype=float).reshape(-1, 3)
        faces = np.asarray(geo.faces, dtype=np.int64).reshape(-1, 3)
        if len(faces):
            out[shape.id] = Mesh(verts, faces)
        if progress is not None:
            progress(len(out), len(products))
        if not it.next():
            break
    return out


def to_frame(points: np.ndarray, world_to_frame: np.ndarray) -> np.ndarray:
    """(n, 3) world points -> the frame of the 4x4 ``world_to_frame`` transform."""
    return points @ world_to_frame[:3, :3].T + world_to_frame[:3, 3]


def z_range(mesh: Mesh, world_to_frame: np.ndarray) -> tuple[float, float]:
    """Lowest and highest vertex height of ``mesh`` in the frame (metres): whether the cut plane
    meets it at all."""
    z = to_frame(mesh.verts, world_to_frame)[:, 2]
    return float(z.min()), float(z.max())


def section(mesh: Mesh, world_to_frame: np.ndarray, z: float) -> shapely.MultiPolygon:
    """The cut of a closed mesh by the plane ``z`` (frame coordinates) as polygons in the frame.

    Each triangle crossing the plane gives one segment; the segments are polygonized and the
    faces nested an odd number of times are the holes (hollow sections)."""
    v = to_frame(mesh.verts, world_to_frame)
    d = v[:, 2] - z
    if np.any(np.abs(d) < 1e-9):  # a vertex exactly on the plane: nudge the plane, not the mesh
        d = d - 1e-6
    tri = mesh.faces
    s = np.sign(d[tri])  # (m, 3)
    crossing = ~((s == s[:, :1]).all(axis=1))
    tri = tri[crossing]
    if not len(tri):
        return shapely.MultiPolygon()
    pts = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = tri[:, i], tri[:, j]
        lo, hi = np.minimum(a, b), np.maximum(a, b)  # one direction per edge: shared edges agree
        cut = np.sign(d[lo]) != np.sign(d[hi])
        denom = np.where(cut, d[lo] - d[hi], 1.0)
        p = v[lo, :2] + (v[hi, :2] - v[lo, :2]) * (d[lo] / denom)[:, None]
        pts.append((p, cut))
    segs = np.full((len(tri), 2, 2), np.nan)
    filled = np.zeros(len(tri), dtype=int)
    for p, cut in pts:
        idx = np.nonzero(cut & (filled < 2))[0]
        segs[idx, filled[idx]] = p[idx]
        filled[idx] += 1
    segs = np.round(segs[filled == 2], 6)
    segs = segs[np.any(segs[:, 0] != segs[:, 1], axis=1)]
    if not len(segs):
        return shapely.MultiPolygon()
    lines = shapely.linestrings(segs)
    faces = shapely.get_parts(shapely.polygonize(lines))
    faces = faces[shapely.area(faces) > 1e-8]
    if not len(faces):
        return shapely.MultiPolygon()
    filled_faces = shapely.polygons(shapely.get_exterior_ring(faces))
    reps = shapely.point_on_surface(faces)
    depth = shapely.contains(filled_faces[None, :], reps[:, None]).sum(axis=1) - 1
    solid = shapely.make_valid(faces[depth % 2 == 0])
    merged = shapely.union_all(solid)
    return (
        merged
        if isinstance(merged, shapely.MultiPolygon)
        else shapely.MultiPolygon([g for g in shapely.get_parts(merged) if isinstance(g, shapely.Polygon)])
    )
