"""The building as built, not as modelled: the segments the LiDAR beam can hit.

Built from the physical geometry of the map (wall faces, column outlines), not from the
perception flags: a wall switched off for localization still reflects the beam. Each wall's
faces are closed by short end caps (the model has only the long faces; a real wall end is solid).
Every deviation from the model is listed in ``perturbations`` by GlobalId, so a comparison
can be scored against it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import shapely
import shapely.ops
from shapely.geometry import LineString

from bimloc.core.errors import BimlocError
from bimloc.core.raycast import geometry_segments
from bimloc.query.features import MapFeature
from bimloc.sim import asbuilt
from bimloc.sim.config import WorldConfig

CORRIDOR = (1.2, 4.0)  # m: clear width of a two-walled corridor
ACROSS = (1.0, 8.0)  # m: free space between a displaced wall and the glass wall facing it
MIN_PASSAGE = 0.9  # m: a wall moved towards the one facing it leaves at least this much room


@dataclass(frozen=True)
class World:
    """As-built static segments ``(S, 4)`` as ``x0 y0 x1 y1``; ``owner[i]`` indexes ``labels``
    (a GlobalId, or ``clutter:N`` / ``partition:N`` for things not in the model). ``visible`` is
    False for glass: the robot cannot drive through it but the LiDAR sees through it."""

    segments: np.ndarray
    owner: np.ndarray
    labels: tuple[str, ...]
    visible: np.ndarray
    perturbations: tuple[dict[str, Any], ...] = field(default=())
    # per segment: probability that a beam hitting it returns nothing (dark or shiny surfaces),
    # on top of the scanner's own random dropouts; None = none
    dropout: np.ndarray | None = None
    walls: tuple[str, ...] = ()  # GlobalIds of the model's walls (missing ones included)

    @property
    def lidar_dropout(self) -> np.ndarray:
        """``dropout`` of the segments the LiDAR sees, in ``lidar_segments`` order."""
        d = self.dropout if self.dropout is not None else np.zeros(len(self.segments))
        return d[self.visible]

    @property
    def lidar_segments(self) -> np.ndarray:
        """The surfaces a LiDAR returns from (glass left out)."""
        return self.segments[self.visible]

    def lines(self) -> shapely.MultiLineString:
        """All physical surfaces, glass included: what the robot must not drive through."""
        s = self.segments
        return shapely.multilinestrings(np.stack([s[:, :2], s[:, 2:]], axis=1))

    def add(self, segs: np.ndarray, label: str, perturbation: dict[str, Any]) -> World:
        """A world with one more object (clutter, partition) not in the model."""
        labels = (*self.labels, label)
        return replace(
            self,
            segments=np.vstack([self.segments, segs]),
            owner=np.concatenate([self.owner, np.full(len(segs), len(labels) - 1)]),
            labels=labels,
            visible=np.concatenate([self.visible, np.ones(len(segs), bool)]),
            dropout=None if self.dropout is None else np.concatenate([self.dropout, np.zeros(len(segs))]),
            perturbations=(*self.perturbations, perturbation),
        )


def _caps(faces: list[np.ndarray], max_cap: float) -> np.ndarray:
    """End caps joining each face end to the nearest end of another face of the same wall."""
    if len(faces) < 2:
        return np.zeros((0, 4))
    ends = np.array([[f[0, :2], f[-1, 2:]] for f in faces])  # (F, 2 ends, 2)
    pts = ends.reshape(-1, 2)
    face_of = np.repeat(np.arange(len(faces)), 2)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    d[face_of[:, None] == face_of[None]] = np.inf
    j = d.argmin(axis=1)
    i = np.arange(len(pts))
    keep = (d[i, j] <= max_cap) & (d[i, j] > 1e-9)
    pairs = {(min(a, b), max(a, b)) for a, b in zip(i[keep], j[keep], strict=True)}
    return np.array([[*pts[a], *pts[b]] for a, b in sorted(pairs)]).reshape(-1, 4)


def _normal(segs: np.ndarray) -> np.ndarray:
    """Unit normal of a wall: perpendicular to its longest segment."""
    d = segs[:, 2:] - segs[:, :2]
    k = np.argmax(np.hypot(d[:, 0], d[:, 1]))
    t = d[k] / np.hypot(*d[k])
    return np.array([-t[1], t[0]])


def _pick(ids: Sequence[str], n: int, rng: np.random.Generator, what: str) -> list[str]:
    if n > len(ids):
        raise BimlocError(
            f"world: cannot pick {n} random walls to {what}: only {len(ids)} seen from the path"
        )
    return [ids[i] for i in sorted(rng.choice(len(ids), size=n, replace=False))] if n else []


def _possible_shift(
    g: str, offset: float, by_el: dict[str, list[np.ndarray]], els: asbuilt.Elements
) -> np.ndarray | None:
    """``offset`` along the wall's normal, or the other way if that way is blocked; None if both
    would pass through another element."""
    n = _normal(np.vstack(by_el[g]))
    for vec in (offset * n, -offset * n):
        if not asbuilt.blockers(g, vec, els):
            return vec
    return None


def _facing_pair(
    movable: Sequence[str],
    taken: set[str],
    kind: str,
    gap: tuple[float, float],
    offsets: tuple[float, float],
    by_el: dict[str, list[np.ndarray]],
    els: asbuilt.Elements,
    rng: np.random.Generator,
    partners: Sequence[str] | None = None,
) -> tuple[str, str, np.ndarray]:
    """A random wall ``g`` with a wall ``h`` facing it across ``gap`` metres of free space, and
    a possible displacement of ``g``: into the corridor for ``kind == "corridor"`` (``h`` stays
    where modelled), either way for ``"glass"`` (``h`` becomes glass, and the storey must go on
    behind it: :func:`asbuilt.behind`). ``h`` is one of ``partners`` (default: any wall ``g`` may
    be)."""
    free = [g for g in movable if g not in taken]
    allowed = set(free if partners is None else partners) - taken
    for i in rng.permutation(len(free)):
        g = free[i]
        for h, width, side in asbuilt.facing(g, els, gap, [x for x in free if x != g and x in allowed]):
            room = width - MIN_PASSAGE
            if room < offsets[0] or (kind == "glass" and not asbuilt.behind(g, h, side, els)):
                continue
            off = rng.uniform(offsets[0], min(offsets[1], room))
            sign = side if kind == "corridor" else side * rng.choice([-1.0, 1.0])
            vec = sign * off * asbuilt.frame(els.by_el[g]).n
            if not asbuilt.blockers(g, vec, els):
                return g, h, vec
    what = "one side of a two-walled corridor" if kind == "corridor" else "a wall with a wall facing it"
    raise BimlocError(f"world: found no {what} seen from the path that can be displaced")


def _lone_glass(
    candidates: Sequence[str], taken: set[str], els: asbuilt.Elements, rng: np.random.Generator
) -> str:
    """A random wall of ``candidates`` (not ``taken``) with the storey behind it on both sides
    (:func:`asbuilt.behind`), to be glass: seen through from either side, beams return from
    beyond it."""
    ok = [h for h in candidates if h not in taken and all(asbuilt.behind(h, h, s, els) for s in (1.0, -1.0))]
    if not ok:
        raise BimlocError("world: found no wall seen from the path with the storey behind it to make glass")
    return ok[int(rng.integers(len(ok)))]


def _shifts(
    cfg: WorldConfig,
    movable: list[str],
    missing: list[str],
    glass: dict[str, bool],
    by_el: dict[str, list[np.ndarray]],
    els: asbuilt.Elements,
    rng: np.random.Generator,
    see_through: Sequence[str] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]], dict[str, str | None]]:
    """Every wall displacement (GlobalId -> (dx, dy)), notes on the paired ones, and the walls
    made glass opposite a displaced one (glass -> displaced), those picked from ``see_through``
    (default: any movable wall). Named ones first (refused if impossible), then the pairs (the
    most constrained picks), then the random ones. Where no wall of ``see_through`` with the
    storey behind it faces a movable one, the glass wall stands on its own (glass -> None;
    :func:`_lone_glass`) and one more wall is displaced at random instead."""
    shifts: dict[str, np.ndarray] = {}
    notes: dict[str, dict[str, Any]] = {}
    new_glass: dict[str, str | None] = {}
    for d in cfg.displaced:
        n = _normal(np.vstack(by_el[d.global_id]))
        vec = np.array([d.dx or 0.0, d.dy or 0.0]) if d.dx is not None or d.dy is not None else d.offset * n
        asbuilt.refuse_impossible(d.global_id, vec, els)
        shifts[d.global_id] = vec
    lo, hi = cfg.displaced_range
    keep = set(missing) | {g for g, v in glass.items() if v}
    facing_kinds = (
        ("corridor", cfg.displaced_corridor, CORRIDOR, cfg.corridor_range),
        ("glass", cfg.glass_opposite, ACROSS, (lo, hi)),
    )
    extra = 0  # displacements a glass wall on its own leaves to the random ones
    for kind, count, gap, offsets in facing_kinds:
        partners = see_through if kind == "glass" else None
        for _ in range(count):
            try:
                g, h, vec = _facing_pair(
                    movable, set(shifts) | keep, kind, gap, offsets, by_el, els, rng, partners
                )
            except BimlocError:
                if kind != "glass" or partners is None:
                    raise
                h = _lone_glass(partners, set(shifts) | keep, els, rng)
                keep.add(h)
                new_glass[h] = None
                extra += 1
                continue
            shifts[g] = vec
            keep.add(h)
            notes[g] = {"corridor_opposite" if kind == "corridor" else "opposite_glass": h}
            if kind == "glass":
                new_glass[h] = g
    pool = [g for g in movable if g not in keep and g not in shifts]
    picked = _pick(pool, cfg.displaced_random + extra, rng, "displace")
    spare = [g for g in pool if g not in picked]
    for g in picked:
        vec = _possible_shift(g, rng.uniform(lo, hi) * rng.choice([-1.0, 1.0]), by_el, els)
        while vec is None and spare:
            g = spare.pop(int(rng.integers(len(spare))))
            vec = _possible_shift(g, rng.uniform(lo, hi) * rng.choice([-1.0, 1.0]), by_el, els)
        if vec is None:
            raise BimlocError(
                f"world: cannot displace {cfg.displaced_random} random walls: the others would pass "
                "through a wall or column"
            )
        shifts[g] = vec
    return shifts, notes, new_glass


def build_world(
    features: Sequence[MapFeature],
    cfg: WorldConfig,
    rng: np.random.Generator,
    inner: Sequence[str] | None = None,
    outer: Sequence[str] | None = None,
) -> World:
    """The as-built static world from the model's wall faces and columns, with glass, missing and
    displaced walls applied as ``cfg`` says. Random removals and the walls made glass opposite a
    displaced one pick from ``inner`` walls, random displacements from ``inner`` and ``outer``
    (the walls the robot sees; default: all walls).

    A removed or glass wall is an as-built error only a LiDAR that sees beyond it can find: the
    beams through it must return from something behind it. Behind a wall on the building's
    outline the simulator has nothing (the outside), so every beam through it would return
    nothing, as from a dark wall, and no 2D LiDAR inside can tell its absence; an inner wall has
    the rest of the storey behind it. The outline is drawn over doors, so a glass wall must also
    have another element behind it in sight (:func:`asbuilt.behind`)."""
    by_el: dict[str, list[np.ndarray]] = {}
    glass: dict[str, bool] = {}
    walls: list[str] = []
    for f in features:
        if f.kind not in ("wall_face", "column") or f.geometry.is_empty:
            continue
        segs = geometry_segments(f.geometry)
        if not len(segs):
            continue
        if f.global_id not in by_el and f.kind == "wall_face":
            walls.append(f.global_id)
        by_el.setdefault(f.global_id, []).append(segs)
        glass[f.global_id] = glass.get(f.global_id, False) or f.glass
    if not by_el:
        raise BimlocError("world: the storey has no wall faces or columns to simulate")
    unknown = [
        g for g in (*cfg.glass_ids, *cfg.missing_ids, *(d.global_id for d in cfg.displaced)) if g not in by_el
    ]
    if unknown:
        raise BimlocError(
            f"world: no wall or column with GlobalId {', '.join(sorted(set(unknown)))} on this storey"
        )

    perturbations: list[dict[str, Any]] = []
    for g in cfg.glass_ids:
        glass[g] = True
    for g in sorted(k for k, v in glass.items() if v):
        if cfg.glass_invisible:
            perturbations.append(
                {"kind": "glass", "global_id": g, "modelled_as_glass": g not in cfg.glass_ids}
            )

    solid = [g for g in walls if not glass[g]]
    removable = solid if inner is None else [g for g in inner if g in solid]
    movable = solid if inner is None else [g for g in (*inner, *(outer or ())) if g in solid]
    missing = list(cfg.missing_ids) + _pick(
        [g for g in removable if g not in cfg.missing_ids], cfg.missing_random, rng, "remove"
    )
    perturbations += [{"kind": "missing", "global_id": g} for g in missing]

    full = {g: np.vstack([*faces, _caps(faces, cfg.max_cap)]) for g, faces in by_el.items()}
    shifts, notes, new_glass = _shifts(
        cfg, movable, missing, glass, by_el, asbuilt.Elements(full), rng, see_through=removable
    )
    for h, g in new_glass.items():
        glass[h] = True
        perturbations.append({"kind": "glass", "global_id": h, "modelled_as_glass": False, "opposite_of": g})
    for g, vec in shifts.items():
        n = _normal(np.vstack(by_el[g]))
        perturbations.append(
            {
                "kind": "displaced",
                "global_id": g,
                "dx": float(vec[0]),
                "dy": float(vec[1]),
                "offset": float(np.hypot(*vec)),
                "normal_offset": float(vec @ n),
                "normal": [float(n[0]), float(n[1])],
                **notes.get(g, {}),
            }
        )

    changed = set(shifts) | set(missing) | {g for g, v in glass.items() if v}
    dark = (
        _pick([g for g in movable if g not in changed], cfg.dark_walls, rng, "make dark")
        if cfg.dark_walls
        else []
    )
    perturbations += [{"kind": "dark", "global_id": g, "dropout": cfg.dark_dropout} for g in dark]

    segs_all, owner, visible = [], [], []
    labels = tuple(g for g in by_el if g not in missing)
    for i, g in enumerate(labels):
        segs = full[g]
        if g in shifts:
            segs = segs + np.tile(shifts[g], 2)
        segs_all.append(segs)
        owner.append(np.full(len(segs), i))
        visible.append(np.full(len(segs), not (glass[g] and cfg.glass_invisible)))
    return World(
        segments=np.vstack(segs_all),
        owner=np.concatenate(owner),
        labels=labels,
        visible=np.concatenate(visible),
        perturbations=tuple(perturbations),
        walls=tuple(walls),
        dropout=np.where(
            np.isin(np.concatenate(owner), [labels.index(g) for g in dark]), cfg.dark_dropout, 0.0
        )
        if dark
        else None,
    )


def box_segments(cx: float, cy: float, w: float, h: float, yaw: float) -> np.ndarray:
    """The four sides of a rotated rectangle (a furniture box or a thin partition)."""
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2 @ np.array([[c, s], [-s, c]]) + [cx, cy]
    return np.hstack([corners, np.roll(corners, -1, axis=0)])


def add_unmodelled(
    world: World,
    path: LineString,
    keep_clear: float,
    cfg: WorldConfig,
    rng: np.random.Generator,
    avoid: shapely.Geometry | None = None,
) -> World:
    """Clutter boxes and extra partitions in the free space, at least ``keep_clear`` from the path
    (so the planned loop stays drivable), off ``avoid`` (people's lanes), crossing no wall."""
    if not cfg.clutter and not cfg.extra_partitions:
        return world
    walls = world.lines()
    lane = path.buffer(keep_clear)
    if avoid is not None and not avoid.is_empty:
        lane = lane.union(avoid)
    specs = [("clutter", i) for i in range(cfg.clutter)] + [
        ("partition", i) for i in range(cfg.extra_partitions)
    ]
    for kind, i in specs:
        for _attempt in range(2000):
            # beside a random point of the path, at a random distance on a random side
            at = rng.uniform(0, path.length)
            (px, py), (qx, qy) = shapely.get_coordinates(
                shapely.line_interpolate_point(path, [at, min(at + 0.1, path.length)])
            )
            heading = np.arctan2(qy - py, qx - px)
            if kind == "clutter":
                w, h = rng.uniform(*cfg.clutter_size, size=2)
                yaw = rng.uniform(0, np.pi)
            else:  # a partition runs along the corridor, not across it
                w, h = rng.uniform(*cfg.partition_length), 0.1
                yaw = heading + rng.normal(0, 0.15)
            off = (keep_clear + 0.5 * max(w, h) * rng.uniform(0.2, 1.0) + rng.uniform(0, 1.5)) * rng.choice(
                [-1, 1]
            )
            x, y = px - off * np.sin(heading), py + off * np.cos(heading)
            segs = box_segments(x, y, w, h, yaw)
            poly = shapely.Polygon(segs[:, :2])
            centre = shapely.Point(x, y)
            sight = shapely.LineString([(x, y), *shapely.ops.nearest_points(path, centre)[0].coords])
            if path.distance(poly) > keep_clear + 1.5 or poly.intersects(lane) or poly.intersects(walls):
                continue
            if sight.intersects(walls):  # behind a wall: never seen from the path
                continue
            world = world.add(
                segs,
                f"{kind}:{i}",
                {
                    "kind": kind,
                    "id": f"{kind}:{i}",
                    "center": [float(x), float(y)],
                    "size": [float(w), float(h)],
                    "yaw": float(yaw),
                },
            )
            walls = world.lines()
            break
        else:
            raise BimlocError(f"world: found no free place for {kind} {i} beside the path")
    return world
