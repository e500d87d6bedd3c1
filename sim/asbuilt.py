"""Walls built elsewhere than modelled, as they really go wrong: which wall faces which across
free space (one side of a corridor moved, a glass wall opposite a moved one), and whether a
displacement is physically possible at all.

A wall's frame is its longest segment: direction ``t``, normal ``n``; its extent is the interval
its segments cover along ``t`` and along ``n``. Two walls face each other when they are parallel,
overlap along ``t`` and the strip between them is free of any other segment. A displacement is
impossible when the area the wall sweeps through (its ends trimmed, where it joins the walls it
abuts) meets another wall or a column: a wall cannot stand inside a column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPoint

from bimloc.core.errors import BimlocError

PARALLEL = np.cos(np.deg2rad(5.0))
MIN_OVERLAP = 2.0  # m along the walls for two walls to face each other
END_TRIM = 0.5  # m at each end of a moved wall where it may slide along the walls it abuts
BEHIND = 20.0  # m: a see-through wall needs another element this close behind it (a 30 m scanner, up to 8 m in front)


@dataclass(frozen=True)
class Frame:
    """A wall's own frame: ``t`` along its longest face, ``n`` its face normal (unit vectors), and
    the wall's extent along each (m)."""

    t: np.ndarray
    n: np.ndarray
    along: tuple[float, float]  # extent along t (m, from the origin)
    across: tuple[float, float]  # extent along n


def frame(segs: np.ndarray) -> Frame:
    """The wall's frame from its longest segment; ``n`` is ``sim.world``'s face normal."""
    d = segs[:, 2:] - segs[:, :2]
    k = np.argmax(np.hypot(d[:, 0], d[:, 1]))
    t = d[k] / np.hypot(*d[k])
    n = np.array([-t[1], t[0]])
    pts = segs.reshape(-1, 2)
    a, c = pts @ t, pts @ n
    return Frame(t, n, (float(a.min()), float(a.max())), (float(c.min()), float(c.max())))


class Elements:
    """Every wall's and column's segments ``by_el`` (GlobalId -> ``(n, 4)``), indexed for
    "what does this area touch" queries."""

    def __init__(self, by_el: dict[str, np.ndarray]):
        self.by_el = by_el
        ids = list(by_el)
        segs = np.vstack([by_el[g] for g in ids])
        self.owner = np.repeat(np.arange(len(ids)), [len(by_el[g]) for g in ids])
        self.ids = ids
        self.tree = shapely.STRtree(shapely.linestrings(np.stack([segs[:, :2], segs[:, 2:]], axis=1)))

    def touched(self, geom: shapely.Geometry, skip: str) -> list[str]:
        """GlobalIds (other than ``skip``) of the elements ``geom`` intersects."""
        hit = {self.ids[self.owner[i]] for i in self.tree.query(geom, predicate="intersects")}
        return sorted(hit - {skip})


def facing(
    g: str, els: Elements, gap: tuple[float, float], walls: list[str]
) -> list[tuple[str, float, float]]:
    """Walls of ``walls`` facing wall ``g`` across free space ``gap`` metres wide: ``(GlobalId,
    gap, side)`` with ``side`` the sign of ``g``'s normal pointing at it."""
    by_el = els.by_el
    fg = frame(by_el[g])
    out = []
    for h in walls:
        if h == g or h not in by_el:
            continue
        fh = frame(by_el[h])
        if abs(fh.t @ fg.t) < PARALLEL:
            continue
        pts = by_el[h].reshape(-1, 2)
        a, c = pts @ fg.t, pts @ fg.n
        lo, hi = max(fg.along[0], a.min()), min(fg.along[1], a.max())
        if hi - lo < MIN_OVERLAP:
            continue
        if c.min() > fg.across[1]:
            side, near, far = 1.0, fg.across[1], c.min()
        elif c.max() < fg.across[0]:
            side, near, far = -1.0, fg.across[0], c.max()
        else:
            continue
        width = abs(far - near)
        if not gap[0] <= width <= gap[1]:
            continue
        # the strip between them must be open: sight lines across it at a quarter, half, 3/4
        sights = [
            LineString([u * fg.t + (near + side * 0.02) * fg.n, u * fg.t + (far - side * 0.02) * fg.n])
            for u in np.linspace(lo, hi, 5)[1:-1]
        ]
        if not any(els.touched(s, g) for s in sights):
            out.append((h, float(width), side))
    return sorted(out, key=lambda x: x[1])


def behind(g: str, h: str, side: float, els: Elements, reach: float = BEHIND) -> bool:
    """Whether the storey goes on behind wall ``h``, seen from wall ``g`` facing it (``side``: the
    sign of ``g``'s normal pointing at ``h``): sight lines leaving ``h``'s far face, straight on
    and 30 degrees either way, at a quarter, half and three quarters of the stretch the two
    share: whether any meets another element within ``reach`` metres. A wall on the building's
    outline has the outside behind it (unless the building wraps round in front of it): made
    see-through, every beam through it returns nothing. ``g`` may be ``h`` itself: then
    ``side`` is the side of its own normal looked at."""
    fg = frame(els.by_el[g])
    pts = els.by_el[h].reshape(-1, 2)
    a, c = pts @ fg.t, pts @ fg.n
    lo, hi = max(fg.along[0], a.min()), min(fg.along[1], a.max())
    far = (c.max() if side > 0 else c.min()) + side * 0.02
    for u in np.linspace(lo, hi, 5)[1:-1]:
        o = u * fg.t + far * fg.n
        for turn in (-np.pi / 6, 0.0, np.pi / 6):
            v = side * (np.cos(turn) * fg.n + np.sin(turn) * fg.t)
            if els.touched(LineString([o, o + reach * v]), h):
                return True
    return False


def blockers(g: str, vec: np.ndarray, els: Elements) -> list[str]:
    """The elements a displacement of wall ``g`` by ``vec`` would pass through (GlobalIds)."""
    segs = els.by_el[g]
    fg = frame(segs)
    pts = segs.reshape(-1, 2)
    swept = MultiPoint(np.vstack([pts, pts + vec])).convex_hull
    lo, hi = fg.along[0] + END_TRIM, fg.along[1] - END_TRIM
    if hi <= lo:
        return []  # a stub: nothing but its ends, which slide along what they abut
    span = 2 * (np.hypot(*vec) + fg.across[1] - fg.across[0] + 1.0)
    mid = 0.5 * (fg.across[0] + fg.across[1])
    band = shapely.Polygon(
        [
            lo * fg.t + (mid - span) * fg.n,
            hi * fg.t + (mid - span) * fg.n,
            hi * fg.t + (mid + span) * fg.n,
            lo * fg.t + (mid + span) * fg.n,
        ]
    )
    zone = swept.intersection(band).difference(MultiPoint(pts).convex_hull.buffer(0.02))
    return [] if zone.is_empty else els.touched(zone, g)


def refuse_impossible(g: str, vec: np.ndarray, els: Elements) -> None:
    """One-line refusal of a wall displaced through another element."""
    hit = blockers(g, vec, els)
    if hit:
        raise BimlocError(
            f"world: wall {g} displaced by ({vec[0]:.2f}, {vec[1]:.2f}) m would pass through "
            f"{', '.join(hit)}: "
            "no building can be built like that"
        )
