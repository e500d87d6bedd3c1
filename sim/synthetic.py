"""A hand-built storey map (no IFC, no store): a ring corridor inside a rectangular outer wall,
the shape of the example building. Lets tests and other layers simulate in memory."""

from __future__ import annotations

from shapely.geometry import LineString, box

from bimloc.query.features import MapFeature

BASE = "urn:bimloc:synthetic:"


def _wall(
    gid: str, a: tuple[float, float], b: tuple[float, float], t: float, glass: bool
) -> list[MapFeature]:
    """The two long faces of a straight wall from ``a`` to ``b`` (centre line), ``t`` thick."""
    (x0, y0), (x1, y1) = a, b
    length = ((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5
    nx, ny = -(y1 - y0) / length * t / 2, (x1 - x0) / length * t / 2
    ex, ey = (x1 - x0) / length * t / 2, (y1 - y0) / length * t / 2  # faces reach the outer corners
    cls = "IfcCurtainWall" if glass else "IfcWallStandardCase"
    faces = []
    for side, sgn in (("L", 1), ("R", -1)):
        line = LineString(
            [(x0 + sgn * nx - ex, y0 + sgn * ny - ey), (x1 + sgn * nx + ex, y1 + sgn * ny + ey)]
        )
        faces.append(
            MapFeature(
                iri=f"{BASE}face/{gid}/{side}",
                kind="wall_face",
                geometry=line,
                element=f"{BASE}{cls}_{gid}",
                global_id=gid,
                ifc_class=cls,
                glass=glass,
            )
        )
    return faces


def ring_corridor(
    width: float = 30.0,
    depth: float = 20.0,
    corridor: float = 2.5,
    thickness: float = 0.2,
    glass: tuple[str, ...] = (),
    columns: bool = True,
) -> list[MapFeature]:
    """Outer walls ``W-S, W-E, W-N, W-W`` round ``width x depth`` (centre lines), inner block
    walls ``I-S, I-E, I-N, I-W`` leaving a ``corridor``-wide ring; ``glass`` names walls that are
    curtain walls; two pilasters ``C-1, C-2`` on the outer walls."""
    t = thickness
    o = (0.0, 0.0, width, depth)
    g = t + corridor  # inner block centre lines: corridor clear width between the faces
    i = (g, g, width - g, depth - g)
    feats: list[MapFeature] = []
    for prefix, (x0, y0, x1, y1) in (("W", o), ("I", i)):
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for k, name in enumerate("SENW"):
            gid = f"{prefix}-{name}"
            feats += _wall(gid, corners[k], corners[(k + 1) % 4], t, gid in glass)
    if columns:
        for n, (cx, cy) in enumerate([(width / 2, t / 2 + 0.15), (width / 2, depth - t / 2 - 0.15)], 1):
            gid = f"C-{n}"
            feats.append(
                MapFeature(
                    iri=f"{BASE}column/{gid}",
                    kind="column",
                    geometry=box(cx - 0.2, cy - 0.2, cx + 0.2, cy + 0.2),
                    element=f"{BASE}IfcColumn_{gid}",
                    global_id=gid,
                    ifc_class="IfcColumn",
                )
            )
    return feats


def corridor_and_rooms(
    length: float = 20.0, corridor: float = 2.0, depth: float = 8.0, door: float = 1.0, thickness: float = 0.2
) -> list[MapFeature]:
    """A corridor ``corridor`` wide along the south of a ``length x depth`` storey, closed at both
    ends (two dead ends), and two rooms north of it, each entered by a ``door`` from the
    corridor: walls ``W-S, W-E, W-N, W-W`` (outer), ``K-1, K-2, K-3`` (the corridor's north side,
    cut by the doors at 1/4 and 3/4 of the length) and ``R-1`` (between the rooms)."""
    t, y = thickness, corridor + thickness
    feats: list[MapFeature] = []
    corners = [(0.0, 0.0), (length, 0.0), (length, depth), (0.0, depth)]
    for k, name in enumerate("SENW"):
        feats += _wall(f"W-{name}", corners[k], corners[(k + 1) % 4], t, False)
    d1, d2 = length / 4, 3 * length / 4
    for gid, (x0, x1) in (
        ("K-1", (0.0, d1 - door / 2)),
        ("K-2", (d1 + door / 2, d2 - door / 2)),
        ("K-3", (d2 + door / 2, length)),
    ):
        feats += _wall(gid, (x0, y), (x1, y), t, False)
    feats += _wall("R-1", (length / 2, y), (length / 2, depth), t, False)
    return feats
