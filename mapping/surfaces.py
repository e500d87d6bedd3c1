"""The surfaces a 2D LiDAR sees of the modelled elements, each with the side it faces: a wall
face faces away from its element's other faces, a column edge faces outwards. Returns hitting a
surface must have come from that side, which keeps the two faces of a wall apart."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import shapely

from bimloc.query.features import MapFeature


@dataclass(frozen=True)
class Surface:
    """One straight piece of a modelled element that a LiDAR sees (storey frame, metres): its ends
    and the normal of the side returns must come from."""

    feature: MapFeature
    a: np.ndarray  # (2,) start
    b: np.ndarray  # (2,) end
    normal: np.ndarray | None  # unit normal of the side it faces; None = not known


@dataclass
class SurfaceResult:
    """The evidence about one surface and its verdict (``status``, as the element verdicts): its
    fitted offset and turn from the model, how much of it was seen, how beams crossed it, from
    how far apart and on how many visits, and, without a verdict, why."""

    status: str
    offset: float = 0.0  # along ``normal`` (m); + = towards the side it faces
    normal: np.ndarray = field(default_factory=lambda: np.zeros(2))
    angle: float = 0.0  # rad, observed direction minus modelled
    coverage: float = 0.0  # share of bins with any evidence
    hit_bins: int = 0
    crossed_share: float = 0.0
    agreement: float = 0.0
    crossings: dict[str, int] = field(default_factory=dict)  # beams across it, by kind (crossing.KINDS)
    viewpoints: float = 0.0  # spread of the origins of the beams through it (m)
    distrust: float = 0.0  # share of its evidence from keyframes the map's self-check distrusts
    pass_gap: float = 0.0  # largest offset difference between two visits that saw it (m)
    visits: int = 0  # visits (passes) that saw it well
    seen: float = 0.0  # length of it seen at the fitted offset (m)
    bend: float = 0.0  # largest departure of a stretch of it from one straight line (m)
    scans: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # keyframe of each return on it
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(0))  # ...and its offset from the model (m)
    reason: str = ""  # why no verdict, where evidence existed


def surfaces(features: list[MapFeature]) -> list[Surface]:
    """Wall faces face away from their element's other faces; column edges face outwards."""
    out: list[Surface] = []
    by_el: dict[str, list[MapFeature]] = {}
    for f in features:
        if f.kind == "wall_face":
            by_el.setdefault(f.element, []).append(f)
    for f in features:
        if f.kind == "wall_face":
            c = shapely.get_coordinates(f.geometry)
            others = [g for g in by_el[f.element] if g.iri != f.iri]
            for a, b in itertools.pairwise(c):
                u = (b - a) / max(np.hypot(*(b - a)), 1e-12)
                n = np.array([-u[1], u[0]])
                nrm = None
                if others:
                    mid = (a + b) / 2
                    o = shapely.get_coordinates(shapely.union_all([g.geometry for g in others]))
                    side = (o - mid) @ n
                    if np.abs(side).max() > 1e-6:
                        nrm = -n if side[np.argmax(np.abs(side))] > 0 else n
                out.append(Surface(f, a, b, nrm))
        elif f.kind == "column":
            ring = shapely.get_coordinates(shapely.geometry.polygon.orient(f.geometry, 1.0).exterior)
            for a, b in itertools.pairwise(ring):
                u = (b - a) / max(np.hypot(*(b - a)), 1e-12)
                out.append(Surface(f, a, b, np.array([u[1], -u[0]])))  # right of a CCW ring = out
    return out
