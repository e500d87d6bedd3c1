"""A path a wheeled robot could drive through the storey, and its timing.

Two kinds of drive (``TrajectoryConfig.mode``): a closed ``loop`` (below), or an open ``route``
from goal to goal through the free space (planned on a grid, :mod:`bimloc.sim.freespace`), where
the robot stops at every goal and turns on the spot towards the next leg: an out-and-back to a
dead end is a U-turn in place, the manoeuvre wheel odometry gets most wrong.

The free space is the building's outline (entrances closed) minus the as-built walls grown by
the robot radius; the region holding the start (or the one with the most wall to follow) is
followed at ``clearance`` from the walls (a wall-following loop, like a tele-operated run round
a corridor), its corners rounded to ``corner_radius``. Speed is limited by the yaw rate, the lateral and the tangential
acceleration, so the robot slows down in turns and starts and stops smoothly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.polygon import orient

from bimloc.core.errors import BimlocError
from bimloc.sim.config import TrajectoryConfig

DS = 0.05  # m, path resampling step
PAUSE = 1.0  # s standing still at the start and the end (lets a localizer settle)


@dataclass(frozen=True)
class Motion:
    """The planned motion. ``path`` is the geometric loop (one lap) or the whole route; the
    arrays are a dense table over time ``t`` (strictly increasing, s from the end of the first
    pause) of arc length ``s``, pose ``(x, y, yaw)`` and forward speed ``v``. During a turn on
    the spot ``s`` and ``xy`` stay put while ``yaw`` changes."""

    path: LineString
    closed: bool
    laps: int
    s: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray  # unwrapped
    t: np.ndarray
    v: np.ndarray
    goals: tuple[tuple[float, float], ...] = ()  # route: the goals driven to, in order
    # route: (start, end, angle) of each turn on the spot, run time in s (first pause included)
    turns: tuple[tuple[float, float, float], ...] = ()

    @property
    def duration(self) -> float:
        return float(self.t[-1] + PAUSE)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses ``(n, 3)`` (x, y, yaw unwrapped), forward speed and yaw rate at ``times`` (s
        from the start)."""
        tt = np.asarray(times, float) - PAUSE
        x = np.interp(tt, self.t, self.xy[:, 0])
        y = np.interp(tt, self.t, self.xy[:, 1])
        yaw = np.interp(tt, self.t, self.yaw)
        v = np.interp(tt, self.t, self.v, left=0.0, right=0.0)
        w = np.interp(tt, self.t, np.gradient(self.yaw, self.t), left=0.0, right=0.0)
        return np.column_stack([x, y, yaw]), v, w


def grow(obstacles: shapely.Geometry, radius: float, **kw) -> shapely.Geometry:
    """``obstacles.buffer(radius)``, part by part then one cascaded union: ~8x faster than GEOS
    buffering a multi-line of thousands of wall segments at once."""
    return shapely.union_all(shapely.buffer(shapely.get_parts(obstacles), radius, **kw))


DOORS = (1.6, 3.0, 6.0)  # m: openings in the outline closed, tried in turn; then the convex hull
MIN_SCORE = 8.0  # m of boundary left after shrinking by 0.3 m: less is a niche, not a place to drive


def footprint(obstacles: shapely.Geometry, door: float | None = 1.6) -> shapely.Geometry:
    """The building's outline with openings up to ``door`` wide closed (a morphological
    closing of the filled outline), so the free space inside does not leak outdoors;
    ``door=None``: the convex hull (walls with wide gaps, e.g. glazing cut from the section)."""
    if door is None:
        return obstacles.convex_hull
    g = door / 2
    grown = grow(obstacles, g, quad_segs=4, join_style="mitre")
    outline = max((Polygon(p.exterior) for p in shapely.get_parts(grown)), key=lambda p: p.area)
    return outline.buffer(-g, quad_segs=8, join_style="mitre")


def _score(p: Polygon) -> float:
    # corridors and rooms joined by doors have the most wall to see; slivers between two walls
    # have a long boundary too, but nothing left once shrunk by a little more room to manoeuvre
    return p.buffer(-0.3, quad_segs=4).length


def free_region(obstacles: shapely.Geometry, robot_radius: float, start: Point | None) -> Polygon:
    """The enclosed free region the robot centre can reach: the one holding ``start`` if given,
    else the one with the most boundary to follow (a corridor ring or rooms joined by doors,
    rather than the biggest closed room). Outlines that leak are closed more and more."""
    grown = grow(obstacles, robot_radius, quad_segs=8)
    best: Polygon | None = None
    for door in (*DOORS, None):
        if door is None and best is not None:
            break  # the convex hull only when no outline closes
        free = footprint(obstacles, door).difference(grown)
        pieces = [p for p in shapely.get_parts(free) if not p.is_empty and p.area > 0.5]
        if start is not None:
            hit = [p for p in pieces if p.contains(start)]
            if hit:
                return hit[0]
            continue
        # a wider entrance closed may enclose a bigger hall: keep the best over all closings
        for p in pieces:
            if _score(p) >= MIN_SCORE or door is None:
                best = p if best is None or _score(p) > _score(best) else best
    if best is not None:
        return best
    if start is not None:
        raise BimlocError(
            f"trajectory: start ({start.x:.2f}, {start.y:.2f}) is not in free space inside the "
            f"building at least {robot_radius} m from every wall"
        )
    raise BimlocError("trajectory: the storey has no free space inside its walls to drive in")


def _round(poly: Polygon, radius: float) -> Polygon:
    """Round concave and convex corners to ``radius`` (closing, then opening)."""
    if radius <= 0:
        return poly
    out = poly.buffer(radius, quad_segs=32).buffer(-2 * radius, quad_segs=32).buffer(radius, quad_segs=32)
    return max(shapely.get_parts(out), key=lambda p: p.area) if not out.is_empty else out


def _loop_at(
    region: Polygon, obstacles: shapely.Geometry, clearance: float, cfg: TrajectoryConfig
) -> LineString | None:
    """The region's outer boundary pulled in to ``clearance`` from the walls, corners rounded to
    the largest radius (up to ``corner_radius``) that keeps the loop clear of every wall."""
    min_gap = cfg.robot_radius + 0.05
    inner = region.buffer(-(clearance - cfg.robot_radius), quad_segs=32)
    if inner.is_empty:
        return None
    core = max(shapely.get_parts(inner), key=lambda p: p.area)
    radius = cfg.corner_radius
    while radius >= 0.05:
        loop = _round(Polygon(core.exterior), radius)
        if not loop.is_empty:
            ring = LineString(orient(loop, 1.0).exterior.coords)
            if ring.distance(obstacles) >= min_gap and ring.length > 4 * np.pi * cfg.robot_radius:
                return ring
        radius *= 0.7
    return None


def wall_loop(region: Polygon, obstacles: shapely.Geometry, cfg: TrajectoryConfig) -> LineString:
    """A wall-following loop at ``clearance``; where that gives a short loop (a small room) or
    none (a narrow corridor), smaller clearances are tried (down to passing through doors) and
    the longest loop is kept."""
    best: LineString | None = None
    clearance = cfg.clearance
    while clearance >= cfg.robot_radius + 0.1:
        ring = _loop_at(region, obstacles, clearance, cfg)
        if ring is not None and (best is None or ring.length > 1.2 * best.length):
            best = ring
        if best is not None and best.length >= 0.6 * cfg.length:
            break
        clearance = clearance * 0.8 if clearance * 0.8 >= cfg.robot_radius + 0.1 else clearance - 1.0
    if best is None:
        raise BimlocError("trajectory: no loop fits in the free space (corridor narrower than the robot?)")
    return best


def waypoint_loop(points: np.ndarray, obstacles: shapely.Geometry, cfg: TrajectoryConfig) -> LineString:
    """A smooth closed curve (periodic spline) through user waypoints; refused if it touches a wall."""
    from scipy.interpolate import splev, splprep

    pts = np.vstack([points, points[:1]])
    tck, _ = splprep([pts[:, 0], pts[:, 1]], s=0, per=True)
    n = max(200, int(LineString(pts).length / DS) * 2)
    x, y = splev(np.linspace(0, 1, n), tck)
    ring = LineString(np.column_stack([x, y]))
    gap = ring.distance(obstacles)
    if gap < cfg.robot_radius:
        raise BimlocError(
            f"trajectory: the loop through the waypoints passes {gap:.2f} m from a wall "
            f"(robot radius {cfg.robot_radius} m)"
        )
    return ring


def _resample_ring(ring: LineString) -> np.ndarray:
    n = max(16, round(ring.length / DS))
    d = np.linspace(0.0, ring.length, n, endpoint=False)
    return shapely.get_coordinates(shapely.line_interpolate_point(ring, d))


def _smooth_periodic(a: np.ndarray, width: int) -> np.ndarray:
    """Circular moving average (arc facets of the buffered polygon would spike the curvature)."""
    if width < 2:
        return a
    k = np.ones(width) / width
    pad = np.concatenate([a[-width:], a, a[:width]])
    out = np.stack([np.convolve(pad[:, j], k, mode="same") for j in range(a.shape[1])], axis=1)
    return out[width:-width]


def _heading(xy: np.ndarray) -> np.ndarray:
    d = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def _start_index(xy: np.ndarray, kappa: np.ndarray, start: tuple[float, ...]) -> int:
    """At the given start, else in the middle of the longest straight stretch."""
    if start:
        return int(np.argmin(np.hypot(*(xy - np.asarray(start[:2])).T)))
    turning = np.abs(kappa) > 0.2
    if not turning.any():
        return 0
    idx = np.flatnonzero(turning)
    n = len(xy)
    dist = np.full(n, n)
    for off in (-n, 0, n):  # circular distance (in samples) to the nearest turning point
        dist = np.minimum(dist, np.abs(np.arange(n)[:, None] - (idx + off)[None]).min(axis=1))
    return int(np.argmax(dist))


def _profile(s: np.ndarray, kappa: np.ndarray, cfg: TrajectoryConfig) -> tuple[np.ndarray, np.ndarray]:
    """Speed and time along s: limited by yaw rate and lateral accel, ramped by tangential accel."""
    k = np.maximum(np.abs(kappa), 1e-9)
    vmax = np.minimum.reduce([np.full_like(k, cfg.speed), cfg.max_yaw_rate / k, np.sqrt(cfg.max_accel / k)])
    ds = np.diff(s)
    v = vmax.copy()
    v[0] = 0.0
    for i in range(1, len(v)):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * cfg.max_accel * ds[i - 1]))
    v[-1] = 0.0
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * cfg.max_accel * ds[i]))
    dt = 2 * ds / np.maximum(v[:-1] + v[1:], 1e-9)
    return v, np.concatenate([[0.0], np.cumsum(dt)])


def leg_profile(
    pts: np.ndarray, cfg: TrajectoryConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Arc length, unwrapped heading, speed and time along an open path of points ``DS`` apart,
    from standstill to standstill."""
    d = np.gradient(pts, axis=0)
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    kappa = np.abs(np.gradient(yaw, s))
    pad = np.pad(kappa, 4, mode="edge")
    kappa = np.max([pad[k : k + len(kappa)] for k in range(9)], axis=0)  # conservative |kappa|
    v, t = _profile(s, kappa, cfg)
    return s, yaw, v, t


def plan(
    obstacles: shapely.Geometry,
    cfg: TrajectoryConfig,
    rng: np.random.Generator | None = None,
    goals: tuple[tuple[float, float], ...] = (),
) -> Motion:
    """The robot's motion through the as-built storey (``obstacles``: every physical surface).
    A random route draws its goals from ``rng``; ``goals`` replays the goals of a route planned
    before (in the model, before the as-built changes moved walls into its way)."""
    start = Point(cfg.start[:2]) if cfg.start else None
    if cfg.mode == "route":
        from bimloc.sim.route import plan_route

        region = free_region(obstacles, cfg.robot_radius + 0.05, start)
        return plan_route(region, obstacles, cfg, rng or np.random.default_rng(0), goals)
    if cfg.waypoints:
        ring = waypoint_loop(np.asarray(cfg.waypoints, float), obstacles, cfg)
    else:
        ring = wall_loop(free_region(obstacles, cfg.robot_radius, start), obstacles, cfg)
    xy = _smooth_periodic(_resample_ring(ring), 7)
    if shapely.Polygon(xy).exterior.is_ccw != (cfg.direction == "ccw"):
        xy = xy[::-1]
    heading = _heading(xy)
    if len(cfg.start) == 3:  # a start heading against the loop's direction turns the loop round
        i = int(np.argmin(np.hypot(*(xy - np.asarray(cfg.start[:2])).T)))
        if np.cos(heading[i] - cfg.start[2]) < 0:
            xy = xy[::-1]
            heading = _heading(xy)
    seg = np.hypot(*(np.roll(xy, -1, axis=0) - xy).T)
    kappa = np.angle(np.exp(1j * (np.roll(heading, -1) - heading))) / np.maximum(seg, 1e-9)
    kappa = np.max([np.roll(np.abs(kappa), k) for k in range(-4, 5)], axis=0)  # conservative |kappa|
    i0 = _start_index(xy, kappa, cfg.start)
    xy, heading, kappa, seg = (np.roll(a, -i0, axis=0) for a in (xy, heading, kappa, seg))
    lap = float(seg.sum())
    closed = lap <= 1.5 * cfg.length
    laps = max(1, round(cfg.length / lap)) if closed else 1
    xy_all = np.vstack([np.tile(xy, (laps, 1)), xy[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.tile(seg, laps))])
    yaw = np.unwrap(np.concatenate([np.tile(heading, laps), heading[:1]]))
    kap = np.concatenate([np.tile(kappa, laps), kappa[:1]])
    if not closed:
        keep = s <= cfg.length
        xy_all, s, yaw, kap = xy_all[keep], s[keep], yaw[keep], kap[keep]
    v, t = _profile(s, kap, cfg)
    return Motion(
        path=LineString(np.vstack([xy, xy[:1]])), closed=closed, laps=laps, s=s, xy=xy_all, yaw=yaw, t=t, v=v
    )
