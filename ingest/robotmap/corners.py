"""Shared corners and the faces that reference them (the paper's Fig. 4).

Walking each visible ring, a face of one wall followed directly by a face of another wall meets
it at a corner: one point, individually identified, that both faces reference as their end and
start. Where the IFC model records the connection (IfcRelConnectsPathElements) the corner points
to it, so the geometry and the model's topology confirm each other; a corner the geometry shows
but the model does not connect is kept and reported. Two collinear walls butting end to end
meet at a joint, not at a corner a detector can see: it is kept for the topology, flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bimloc.ingest.robotmap.walls import Piece, WallGeometry


@dataclass
class Corner:
    """A point where faces of different walls meet (storey frame, metres), shared by both faces."""

    point: tuple[float, float]
    owners: tuple[int, ...]  # Outline indices of the walls it joins (sorted)
    collinear: bool  # a straight joint between collinear walls, not a visible corner
    connections: list[str] = field(default_factory=list)  # IfcRelConnectsPathElements IRIs


@dataclass
class Face:
    """One face of a wall outline: a polyline (storey frame, metres) with the wall on its left, and
    the corners it starts and ends at, if any."""

    owner: int
    coords: np.ndarray  # (n, 2), wall material on the left
    start: int | None = None  # index into the corner list
    end: int | None = None


def faces_and_corners(
    rings: list[list[Piece]], corner_walls: set[int], cfg: WallGeometry
) -> tuple[list[Face], list[Corner]]:
    """Faces (of walls only) and the corners between faces of different walls in ``corner_walls``
    (walls whose rule yields corner features)."""
    faces: list[Face] = []
    corners: list[Corner] = []
    where: dict[tuple[float, float], int] = {}
    cos_joint = math.cos(math.radians(10.0))
    for pieces in rings:
        ring_faces: list[Face | None] = []
        for p in pieces:
            long_enough = float(np.linalg.norm(np.diff(p.coords, axis=0), axis=1).sum()) >= cfg.min_length
            if p.is_face and p.owner is not None and long_enough:
                ring_faces.append(Face(p.owner, p.coords))
            else:
                ring_faces.append(None)
        n = len(pieces)
        for i in range(n):
            a, b = ring_faces[i], ring_faces[(i + 1) % n]
            if a is None or b is None or a is b or a.owner == b.owner:
                continue
            if a.owner not in corner_walls or b.owner not in corner_walls:
                continue
            pt = (round(float(a.coords[-1][0]), 4), round(float(a.coords[-1][1]), 4))
            k = where.get(pt)
            if k is None:
                collinear = float(pieces[i].end_dir @ pieces[(i + 1) % n].start_dir) >= cos_joint
                k = where[pt] = len(corners)
                corners.append(Corner(pt, tuple(sorted({a.owner, b.owner})), collinear))
            else:
                c = corners[k]
                c.owners = tuple(sorted({*c.owners, a.owner, b.owner}))
            a.end, b.start = k, k
        faces.extend(f for f in ring_faces if f is not None)
    return faces, corners


def link_connections(corners: list[Corner], connections: dict[frozenset[int], list[str]]) -> None:
    """Point each corner at the IfcRelConnectsPathElements joining any pair of its walls."""
    for c in corners:
        rels: set[str] = set()
        for i, a in enumerate(c.owners):
            for b in c.owners[i + 1 :]:
                rels.update(connections.get(frozenset((a, b)), ()))
        c.connections = sorted(rels)
