"""People walking through the beam (the paper's third run), two legs swinging in gait as the
2D LiDAR close to the floor sees them. Either all walk one offset copy of the robot's loop,
either way round (``people_paths = "lane"``), or each walks their own route through the free
space, between two random places, back and forth (``"own"``): they cross the robot's path,
come towards it in corridors and step out of doors, as people in an office do."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString

STRIDE = 0.3  # m, leg swing amplitude front-to-back is half this
HIP = 0.12  # m, half the distance between the legs
CADENCE = 0.9  # Hz of the gait per metre/second of walking speed


def _lanes(path: LineString, walls: shapely.Geometry) -> list[LineString]:
    """Offset copies of the loop that keep a walker's legs clear of walls and of the robot."""
    good, spare = [], []
    closed = path.is_ring
    for d in np.linspace(-1.5, 1.5, 31):
        if closed:  # offset_curve mangles closed rings: grow or shrink the enclosed polygon
            grown = shapely.Polygon(path.coords).buffer(float(d), quad_segs=16)
            if grown.is_empty or grown.geom_type != "Polygon":
                continue
            lane = LineString(grown.exterior.coords)
        else:
            lane = path.offset_curve(float(d), quad_segs=16)
        if not isinstance(lane, LineString) or lane.length < 0.5 * path.length:
            continue
        if lane.distance(walls) >= HIP + 0.25:
            (good if abs(d) >= 0.55 else spare).append(lane)
    return good or spare or [path]


def walkers(
    path: LineString, walls: shapely.Geometry, n: int, speed: float, rng: np.random.Generator
) -> tuple[list[LineString], list[dict[str, Any]]]:
    """Each walker's lane, start (arc length), direction and speed; listed in the companion."""
    if not n:
        return [], []
    lanes = _lanes(path, walls)
    # one lane for everybody (walking both ways round): it leaves room beside the path for clutter
    lane = lanes[int(rng.integers(0, len(lanes)))]
    picked = [lane] * n
    info = [
        {
            "kind": "person",
            "id": f"person:{i}",
            "start_s": float(rng.uniform(0, lane.length)),
            "direction": int(rng.choice([-1, 1])),
            "speed": float(speed * rng.uniform(0.8, 1.2)),
            "lateral": float(shapely.Point(lane.coords[0]).distance(path)),
        }
        for i in range(n)
    ]
    return picked, info


WALK = (8.0, 40.0)  # m: path cost range of a person's own route


ROUTES = 20  # routes drawn per person before giving up on them
STARTS = 20  # starts along a route tried before drawing another route


def own_routes(
    grid,
    n: int,
    speed: float,
    rng: np.random.Generator,
    clears: Callable[[LineString, dict[str, Any]], bool] | None = None,
) -> tuple[list[LineString], list[dict[str, Any]]]:
    """Each person's own route on the free-space ``grid`` (a :class:`~bimloc.sim.freespace.FreeGrid`
    for a person's width), walked back and forth from a random point of it. ``clears(route,
    person)`` may refuse a walker (e.g. one who would walk through the robot): their start and
    then their route are drawn again; a person no draw clears is left out."""
    from bimloc.sim.freespace import resample, trace

    cells = np.flatnonzero(grid.inside) if n else np.zeros(0, np.int64)
    routes, info = [], []
    for i in range(n):
        for _route in range(ROUTES):
            a = int(cells[rng.integers(len(cells))])
            dist, pred = grid.distances(a)
            far = cells[(dist[cells] >= WALK[0]) & (dist[cells] <= WALK[1])]
            if not len(far):
                far = cells[np.isfinite(dist[cells]) & (dist[cells] > 1.0)]
            if not len(far):
                continue
            b = int(far[rng.integers(len(far))])
            line = LineString(resample(grid.centre(trace(pred, a, b)), 0.1))
            person = {
                "kind": "person",
                "id": f"person:{i}",
                "start_s": 0.0,
                "direction": 1,
                "speed": float(speed * rng.uniform(0.8, 1.2)),
                "back_and_forth": True,
                "route": [list(map(float, line.coords[0])), list(map(float, line.coords[-1]))],
            }
            for _start in range(STARTS):
                person = {**person, "start_s": float(rng.uniform(0, 2 * line.length))}
                if clears is None or clears(line, person):
                    break
            else:
                continue
            routes.append(line)
            info.append(person)
            break
    return routes, info


def clear_of(times: np.ndarray, robot_xy: np.ndarray, min_gap: float) -> Callable[[LineString, dict], bool]:
    """Whether a walker's legs stay ``min_gap`` from the robot's centre (at ``robot_xy`` at
    ``times``) all along: the robot does not dodge people, so nobody may walk through it."""

    def clears(route: LineString, person: dict[str, Any]) -> bool:
        feet = legs([route], [person], times)
        return bool(np.hypot(*(feet - robot_xy[:, None]).transpose(2, 0, 1)).min() >= min_gap)

    return clears


def _walked(p: dict[str, Any], length: float, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length along the route and walking direction (+1 / -1) at ``times``."""
    u = p["start_s"] + p["direction"] * p["speed"] * times
    if not p.get("back_and_forth"):
        return np.mod(u, length), np.full(len(times), float(p["direction"]))
    u = np.mod(u, 2 * length)
    return np.where(u < length, u, 2 * length - u), np.where(u < length, 1.0, -1.0)


def legs(lanes: list[LineString], people: list[dict[str, Any]], times: np.ndarray) -> np.ndarray:
    """Leg centres ``(len(times), 2 * len(people), 2)`` at each time."""
    out = np.zeros((len(times), 2 * len(people), 2))
    for j, (path, p) in enumerate(zip(lanes, people, strict=True)):
        length = path.length
        s, way = _walked(p, length, times)
        here = shapely.get_coordinates(shapely.line_interpolate_point(path, s))
        if path.is_ring:
            back, ahead = s, np.mod(s + 0.1, length)
        else:
            back, ahead = np.clip(s - 0.1, 0.0, length), np.clip(s + 0.1, 0.0, length)
        t = shapely.get_coordinates(shapely.line_interpolate_point(path, ahead)) - shapely.get_coordinates(
            shapely.line_interpolate_point(path, back)
        )
        t *= way[:, None]
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
        nrm = np.column_stack([-t[:, 1], t[:, 0]])
        body = here
        swing = 0.5 * STRIDE * np.sin(2 * np.pi * CADENCE * p["speed"] * times)[:, None] * t
        out[:, 2 * j] = body + HIP * nrm + swing
        out[:, 2 * j + 1] = body - HIP * nrm - swing
    return out
