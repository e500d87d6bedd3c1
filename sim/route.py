"""An open drive from goal to goal, with turns on the spot between the legs.

A tele-operated survey run does not follow one loop: it drives down a corridor to its end, stops,
turns round on the spot and comes back, then takes a side corridor. Here the goals are the
``waypoints`` in order, or drawn at random in the free space: each next goal is picked among
random cells by how much new ground its path covers, and until ``uturns`` U-turns are in the
route, by whether leaving for it means turning back (> 150 degrees). Each leg is the
shortest centre-keeping path on the free-space grid, smoothed; at each goal the robot stops and
turns in place (yaw rate ramped by ``max_yaw_accel``, capped by ``max_yaw_rate``).
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from bimloc.core.errors import BimlocError
from bimloc.sim.config import TrajectoryConfig
from bimloc.sim.freespace import FreeGrid, free_grid, resample, smooth_path, trace

DS = 0.05  # m, leg resampling step
STOP = 0.5  # s standing still before and after a turn on the spot
UTURN = np.deg2rad(150.0)  # a turn at a goal sharper than this is a U-turn
CANDIDATES = 40  # random cells tried for each next goal
LEG = (6.0, 45.0)  # m: path cost range of a random leg
SMOOTH = 1.0  # m: moving-average window of a leg
TURN_DT = 0.02  # s: sampling of a turn on the spot
SLACK = 1.05  # cell paths zig-zag: smoothed, a route is a few per cent shorter than its cells


class UnreachableError(BimlocError):
    """A goal of the route cannot be reached through the free space."""


def _wrap(a: float) -> float:
    return float(np.angle(np.exp(1j * a)))


def _departure(pts: np.ndarray, ahead: float = 1.0) -> float:
    """Heading of the first ``ahead`` metres of a path (a cell path's first step is jagged)."""
    d = np.hypot(*(pts - pts[0]).T)
    j = int(np.argmax(d >= ahead)) if (d >= ahead).any() else len(pts) - 1
    v = pts[j] - pts[0]
    return float(np.arctan2(v[1], v[0]))


def _length(pts: np.ndarray) -> float:
    return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


def random_goals(grid: FreeGrid, cfg: TrajectoryConfig, rng: np.random.Generator) -> list[np.ndarray]:
    """Cell paths (storey-frame points) of the legs of a random route of at least ``cfg.length``."""
    wide = np.flatnonzero(grid.inside & (grid.clear >= min(0.3, 0.5 * grid.clear.max())))
    cur = grid.cell(cfg.start[:2]) if cfg.start else int(wide[rng.integers(len(wide))])
    legs: list[np.ndarray] = []
    visited = grid.centre(np.array([cur]))
    arrival: float | None = None
    total, uturns = 0.0, 0
    while total < SLACK * cfg.length:
        dist, pred = grid.distances(cur)
        pool = wide[(dist[wide] >= LEG[0]) & (dist[wide] <= LEG[1])]
        if not len(pool):
            pool = wide[np.isfinite(dist[wide]) & (dist[wide] > 2.0)]
        if not len(pool):
            raise BimlocError("trajectory: the free space is too small for a route (no goal 2 m away)")
        seen = LineString(visited) if len(visited) > 1 else Point(visited[0])
        best, best_score = None, -np.inf
        for c in rng.choice(pool, size=min(CANDIDATES, len(pool)), replace=False):
            pts = grid.centre(trace(pred, cur, int(c)))
            if len(pts) < 2:
                continue
            turn = 0.0 if arrival is None else abs(_wrap(_departure(pts) - arrival))
            novelty = float(np.minimum(shapely.distance(shapely.points(pts[::5]), seen), 5.0).mean())
            score = novelty + min(_length(pts), 30.0) / 30.0
            if uturns < cfg.uturns and arrival is not None:
                score += 10.0 * (turn > UTURN)
            if score > best_score:
                best, best_score = (pts, turn), score
        if best is None:
            raise BimlocError("trajectory: found no reachable goal for the next leg of the route")
        pts, turn = best
        uturns += turn > UTURN
        legs.append(pts)
        total += _length(pts)
        visited = np.vstack([visited, pts])
        cur = grid.cell(pts[-1])
        back = pts[-1] - pts[max(0, len(pts) - 1 - int(1.0 / grid.res))]
        arrival = float(np.arctan2(back[1], back[0]))
    return legs


def waypoint_legs(grid: FreeGrid, waypoints: np.ndarray) -> list[np.ndarray]:
    """Cell paths between consecutive waypoints, refused if a waypoint cannot be reached."""
    cells = [grid.cell(p) for p in waypoints]
    legs = []
    for a, b, wp in zip(cells[:-1], cells[1:], waypoints[1:], strict=True):
        _, pred = grid.distances(a)
        path = trace(pred, a, b)
        if not len(path):
            raise UnreachableError(
                f"trajectory: waypoint ({wp[0]:.2f}, {wp[1]:.2f}) cannot be reached through the free space"
            )
        legs.append(grid.centre(path))
    return legs


def turn_table(dyaw: float, cfg: TrajectoryConfig) -> tuple[np.ndarray, np.ndarray]:
    """Times and yaw offsets (from 0 to ``dyaw``) of a turn on the spot: a trapezoidal (or
    triangular, for a short turn) yaw-rate profile, at rest before and after."""
    a, w = cfg.max_yaw_accel, cfg.max_yaw_rate
    ang = abs(dyaw)
    t_acc = min(w / a, np.sqrt(ang / a))
    w_top = a * t_acc
    t_cruise = max(0.0, (ang - a * t_acc**2) / w_top) if w_top > 0 else 0.0
    duration = 2 * t_acc + t_cruise
    t = np.linspace(0.0, duration, max(3, int(np.ceil(duration / TURN_DT)) + 1))
    up = 0.5 * a * np.minimum(t, t_acc) ** 2
    mid = w_top * np.clip(t - t_acc, 0.0, t_cruise)
    td = np.clip(t - t_acc - t_cruise, 0.0, t_acc)
    down = w_top * td - 0.5 * a * td**2
    return t, np.sign(dyaw) * (up + mid + down)


def plan_route(
    region: Polygon,
    obstacles: shapely.Geometry,
    cfg: TrajectoryConfig,
    rng: np.random.Generator,
    goals: tuple[tuple[float, float], ...] = (),
):
    """The route's motion through ``region`` (the robot-centre free space): through ``goals``
    (a route planned before, e.g. in the model before the as-built changes) or the waypoints,
    else random goals."""
    from bimloc.sim.trajectory import PAUSE, Motion, leg_profile

    grid = free_grid(region, cfg.grid)
    fixed = goals or cfg.waypoints
    legs = waypoint_legs(grid, np.asarray(fixed, float)) if fixed else random_goals(grid, cfg, rng)
    min_gap = cfg.robot_radius + 0.02
    parts_t, parts_s, parts_xy, parts_yaw, parts_v, turns = [], [], [], [], [], []
    t0 = s0 = 0.0
    yaw_now: float | None = None
    for leg in legs:
        pts = resample(smooth_path(leg, obstacles, min_gap, SMOOTH), DS)
        if len(pts) < 3:
            continue
        s, yaw, v, t = leg_profile(pts, cfg)
        if yaw_now is not None:
            dyaw = _wrap(yaw[0] - yaw_now)
            tt, yy = turn_table(dyaw, cfg)
            tt = np.concatenate([[0.0], STOP + tt, [2 * STOP + tt[-1]]])
            yy = yaw_now + np.concatenate([[0.0], yy, [yy[-1]]])
            parts_t.append(t0 + tt[1:])
            parts_yaw.append(yy[1:])
            parts_xy.append(np.repeat(pts[:1], len(tt) - 1, axis=0))
            parts_s.append(np.full(len(tt) - 1, s0))
            parts_v.append(np.zeros(len(tt) - 1))
            turns.append((PAUSE + t0 + STOP, PAUSE + t0 + tt[-2], dyaw))
            t0 += tt[-1]
            yaw = yaw - yaw[0] + yy[-1]
            first = 1  # the leg's first sample is the turn's last
        else:
            first = 0
        parts_t.append(t0 + t[first:])
        parts_s.append(s0 + s[first:])
        parts_xy.append(pts[first:])
        parts_yaw.append(yaw[first:])
        parts_v.append(v[first:])
        t0, s0, yaw_now = t0 + t[-1], s0 + s[-1], float(yaw[-1])
    if not parts_t:
        raise BimlocError("trajectory: the route has no leg long enough to drive")
    xy = np.vstack(parts_xy)
    ends = [tuple(map(float, leg[0])) for leg in legs[:1]] + [tuple(map(float, leg[-1])) for leg in legs]
    return Motion(
        path=LineString(xy),
        closed=False,
        laps=1,
        s=np.concatenate(parts_s),
        xy=xy,
        yaw=np.concatenate(parts_yaw),
        t=np.concatenate(parts_t),
        v=np.concatenate(parts_v),
        goals=tuple(ends),
        turns=tuple(turns),
    )
