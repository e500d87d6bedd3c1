"""Where on the storey is the robot? A global search for the first pose, from the map alone.

The map's opaque faces are rasterised into a likelihood field (each cell: how likely a beam
ends there, a Gaussian of the distance to the nearest face). The first scans (points of the
first metre or so, put into the first scan's frame by odometry) are matched against it over
every free-space position of the storey x every heading, by branch and bound (Hess et al.,
"Real-time loop closure in 2D LIDAR SLAM", 2016): a node covers a 2^h x 2^h block of positions
at one heading, and its bound, the score on a grid holding the maximum of each such block, is
never below the score of any position inside, so whole blocks that cannot beat a threshold are
dropped unseen. The best pose is refined on a finer local grid (bilinear field).

Before answering it checks that the answer is unique: every pose scoring within ``margin`` of
the best is kept during the search, and if one of them lies well apart (``separation`` metres,
or ``separation_yaw`` radians) the scan fits two places and the search refuses, naming both.
It also refuses when the best score is too low to be the map at all (``min_score``: the mean
likelihood per point), or the storey has no free space to search. A beam's hit scores the
field; a point halfway along the beam costs it (beams do not pass through walls): without that
penalty, dense parts of the map (rows of small rooms) outscore the true pose. :mod:`bimloc.localizer.lost`
re-localises near a known pose from semantic features; this module needs no pose at all.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage

from bimloc.core import se2
from bimloc.core.bag import Scan, Sensor
from bimloc.localizer.config import GlobalConfig
from bimloc.localizer.extract import scan_points
from bimloc.query.features import MapFeature
from bimloc.query.occupancy import OCCUPIED, rasterise


@dataclass(frozen=True)
class GlobalResult:
    """What the whole-storey search found, with its nearest rival kept beside it: a best
    score that a far-away place nearly matches is a guess, and the caller refuses it."""

    pose: np.ndarray | None  # storey frame (x, y, yaw) of the first scan's base; None: refused
    reason: str  # why it was refused, or what was found
    score: float  # best mean likelihood per point (0..1)
    rival: float  # best score of a pose well apart from the best (0 if none)
    rival_pose: np.ndarray | None
    seconds: float  # CPU seconds of the search
    points: int  # scan points matched
    # the best pose and every other place scoring at least ``candidate_margin`` of it, each
    # ``separation`` apart (best first): what a verification by tracking chooses from
    candidates: tuple[np.ndarray, ...] = ()


@dataclass(frozen=True)
class Field:
    """The likelihood field and the free space of a storey, on one grid (row = y)."""

    likelihood: np.ndarray  # (H, W) float32, 0..1
    free: np.ndarray  # (H, W) bool: robot-centre positions to search
    x0: float  # storey-frame x, y of cell (0, 0)'s centre
    y0: float
    res: float


def likelihood_field(features: list[MapFeature], cfg: GlobalConfig) -> Field:
    """Rasterise the perceivable opaque faces; free space is every cell inside the convex hull
    of the faces and ``clearance`` away from them (positions outside the building score badly
    anyway: their beams would pass through walls)."""
    grid = rasterise(features, cfg.resolution, margin=1.0)
    occ = grid.cells == OCCUPIED
    res = grid.resolution
    dist = ndimage.distance_transform_edt(~occ) * res
    lik = np.exp(-0.5 * (dist / cfg.sigma) ** 2).astype(np.float32)
    x0, y0 = grid.origin[0] + res / 2, grid.origin[1] + res / 2
    hull = shapely.MultiPoint(grid.occupied_points()).convex_hull
    yy, xx = np.mgrid[0 : occ.shape[0], 0 : occ.shape[1]]
    inside = shapely.contains_xy(hull, x0 + xx * res, y0 + yy * res)
    return Field(lik, inside & (dist >= cfg.clearance), x0, y0, res)


@dataclass(frozen=True)
class ScanPoints:
    """What the first scans say, in the first scan's base frame (m): where beams ended (should
    lie on a face), and points the beams passed through (should not)."""

    hits: np.ndarray  # (n, 2)
    through: np.ndarray  # (m, 2)

    def thinned(self, n: int) -> ScanPoints:
        """At most ``n`` points of each kind, evenly spread along the scan."""
        return ScanPoints(_thin(self.hits, n), _thin(self.through, n))


def _thin(points: np.ndarray, n: int) -> np.ndarray:
    return points if len(points) <= n else points[np.linspace(0, len(points) - 1, n).astype(int)]


def _one_per_cell(points: np.ndarray, res: float) -> np.ndarray:
    key = np.floor(points / res).astype(np.int64)
    _, first = np.unique(key[:, 0] * 1_000_003 + key[:, 1], return_index=True)
    return points[np.sort(first)]


def first_points(scans: list[Scan], sensor: Sensor, cfg: GlobalConfig) -> ScanPoints:
    """Beam endpoints of the first scans in the first scan's base frame (odometry between
    them), within ``max_range``, one per field cell (they crowd near walls otherwise) and
    thinned evenly to ``max_points``; and as many points halfway along beams longer than 1 m."""
    hits, through = [np.zeros((0, 2))], [np.zeros((0, 2))]
    odom0 = scans[0].odom if scans else np.zeros(3)
    for s in scans:
        rel = se2.between(odom0, s.odom)
        p = se2.from_frame(
            rel,
            scan_points(
                s.ranges, s.angles, sensor.mount, sensor.range_min, min(sensor.range_max, cfg.max_range)
            ),
        )
        o = se2.from_frame(rel, sensor.origin[None, :])[0]
        hits.append(p)
        far = np.hypot(*(p - o).T) > 1.0
        through.append(o + cfg.through_fraction * (p[far] - o))
    return ScanPoints(
        _thin(_one_per_cell(np.concatenate(hits), cfg.resolution), cfg.max_points),
        _thin(_one_per_cell(np.concatenate(through), cfg.resolution), cfg.max_points),
    )


def _pyramid(lik: np.ndarray, levels: int, op=np.maximum) -> list[np.ndarray]:
    """``out[h][y, x]`` = max (``op``) of ``lik`` over the block ``[y, y + 2^h) x [x, x + 2^h)``."""
    out = [lik]
    for h in range(1, levels + 1):
        s = 2 ** (h - 1)
        g = out[-1]
        m = g.copy()
        m[:, :-s] = op(g[:, :-s], g[:, s:])
        m[:-s, :] = op(m[:-s, :], m[s:, :])
        out.append(m)
    return out


def _gather(grid: np.ndarray, ix: np.ndarray, iy: np.ndarray, it: np.ndarray, off_x, off_y) -> np.ndarray:
    """Summed field at each node's position plus its rotated points' cell offsets (``off_x``,
    ``off_y``, per heading); points off the grid score 0."""
    cx = ix[:, None] + off_x[it]
    cy = iy[:, None] + off_y[it]
    rows, cols = grid.shape
    ok = (cx >= 0) & (cy >= 0) & (cols > cx) & (rows > cy)
    return np.where(ok, grid[np.clip(cy, 0, rows - 1), np.clip(cx, 0, cols - 1)], 0.0).sum(axis=1)


@dataclass(frozen=True)
class _Rotated:
    """Both point sets rotated to every heading, in whole cells ((yaws, points) offsets)."""

    hx: np.ndarray
    hy: np.ndarray
    tx: np.ndarray
    ty: np.ndarray

    @classmethod
    def of(cls, pts: ScanPoints, yaws: np.ndarray, res: float) -> _Rotated:
        return cls(*_rotated(pts.hits, yaws, res), *_rotated(pts.through, yaws, res))


def _score(hi: np.ndarray, lo: np.ndarray, ix, iy, it, rot: _Rotated, weight: float) -> np.ndarray:
    """Hits on ``hi`` minus ``weight`` x the points passed through on ``lo``: at one level of the
    pyramids (max for hits, min for the penalty) this bounds every position of the block."""
    return _gather(hi, ix, iy, it, rot.hx, rot.hy) - weight * _gather(lo, ix, iy, it, rot.tx, rot.ty)


def _bilinear(lik: np.ndarray, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    x0, y0 = np.floor(fx).astype(int), np.floor(fy).astype(int)
    ax, ay = fx - x0, fy - y0
    rows, cols = lik.shape

    def at(y: np.ndarray, x: np.ndarray) -> np.ndarray:
        ok = (x >= 0) & (y >= 0) & (x < cols) & (y < rows)
        return np.where(ok, lik[np.clip(y, 0, rows - 1), np.clip(x, 0, cols - 1)], 0.0)

    return (
        at(y0, x0) * (1 - ax) * (1 - ay)
        + at(y0, x0 + 1) * ax * (1 - ay)
        + at(y0 + 1, x0) * (1 - ax) * ay
        + at(y0 + 1, x0 + 1) * ax * ay
    )


def _field_at(f: Field, points: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """Summed bilinear field at ``points`` (base frame) seen from each pose of ``cand``."""
    c, s = np.cos(cand[:, 2])[:, None], np.sin(cand[:, 2])[:, None]
    wx = cand[:, 0:1] + c * points[:, 0] - s * points[:, 1]
    wy = cand[:, 1:2] + s * points[:, 0] + c * points[:, 1]
    return _bilinear(f.likelihood, (wx - f.x0) / f.res, (wy - f.y0) / f.res).sum(axis=1)


def _refine(
    f: Field, pts: ScanPoints, pose: np.ndarray, step_yaw: float, weight: float
) -> tuple[np.ndarray, float]:
    """Two finer local searches (half, then an eighth of a cell and of a heading step, over
    +-4 steps each way) on the bilinear field; returns the pose and its score per hit."""
    best, best_s = pose, 0.0
    for frac in (0.5, 0.125):
        d = np.arange(-4, 5) * f.res * frac
        gx, gy, gt = np.meshgrid(d, d, np.arange(-4, 5) * step_yaw * frac, indexing="ij")
        cand = best + np.stack([gx.ravel(), gy.ravel(), gt.ravel()], axis=1)
        score = _field_at(f, pts.hits, cand) - weight * _field_at(f, pts.through, cand)
        i = int(np.argmax(score))
        best, best_s = cand[i], float(score[i])
    best[2] = se2.wrap(best[2])
    return best, best_s / len(pts.hits)


def _rotated(points: np.ndarray, yaws: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray]:
    """Points rotated to every heading, in whole cells: (yaws, points) x and y offsets."""
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    return (
        np.rint((c * points[:, 0] - s * points[:, 1]) / res).astype(np.int32),
        np.rint((s * points[:, 0] + c * points[:, 1]) / res).astype(np.int32),
    )


def _branch_and_bound(f: Field, pts: ScanPoints, yaws: np.ndarray, cfg: GlobalConfig):
    """Every leaf (cell position, heading index) whose score may reach ``margin`` of the best
    (at most ``max_nodes`` per level: the best ones), with those scores."""
    rot = _Rotated.of(pts, yaws, f.res)
    top, w = cfg.levels, cfg.through_weight
    hi, lo = _pyramid(f.likelihood, top), _pyramid(f.likelihood, top, np.minimum)
    frees = _pyramid(f.free.astype(np.float32), top)
    block = 2**top
    ry, rx = np.nonzero(frees[top][::block, ::block] > 0)
    ix, iy = np.repeat(rx * block, len(yaws)), np.repeat(ry * block, len(yaws))
    it = np.tile(np.arange(len(yaws)), len(ry))
    bound = _score(hi[top], lo[top], ix, iy, it, rot, w)
    # greedy descents from the best roots give real scores: the threshold that prunes the rest
    threshold = -np.inf
    for j in np.argsort(bound)[::-1][: cfg.greedy_starts]:
        bx, by, bt = ix[j : j + 1], iy[j : j + 1], it[j : j + 1]
        for h in range(top - 1, -1, -1):
            bx, by, bt = _children(bx, by, bt, 2**h, frees[h])
            if not len(bx):
                break
            sc = _score(hi[h], lo[h], bx, by, bt, rot, w)
            k = int(np.argmax(sc))
            bx, by, bt = bx[k : k + 1], by[k : k + 1], bt[k : k + 1]
        else:
            threshold = max(threshold, float(sc[k]) * cfg.margin)
    for h in range(top - 1, -1, -1):
        keep = bound >= threshold
        if keep.sum() > cfg.max_nodes:  # too many near-equal blocks: keep the best
            keep &= bound >= np.partition(bound, -cfg.max_nodes)[-cfg.max_nodes]
        ix, iy, it = _children(ix[keep], iy[keep], it[keep], 2**h, frees[h])
        bound = _score(hi[h], lo[h], ix, iy, it, rot, w)
    if len(bound):
        threshold = max(threshold, float(bound.max()) * cfg.margin)
    keep = bound >= threshold
    return ix[keep], iy[keep], it[keep], bound[keep]


def search(f: Field, pts: ScanPoints, cfg: GlobalConfig) -> GlobalResult:
    """Branch and bound over free positions x headings on a thinned set of the points, then
    the best leaves scored on all points and refined; see the module docstring."""
    c0 = time.process_time()
    n = len(pts.hits)

    cands: list[np.ndarray] = []

    def refuse(reason: str, score: float = 0.0, rival: float = 0.0, rp=None) -> GlobalResult:
        return GlobalResult(None, reason, score, rival, rp, time.process_time() - c0, n, tuple(cands))

    if n < cfg.min_points:
        return refuse(f"the first scans have {n} usable points (need {cfg.min_points})")
    if not f.free.any():
        return refuse("the storey has no enclosed free space to search")
    r_max = float(np.max(np.hypot(*pts.hits.T)))
    step_yaw = min(cfg.max_yaw_step, f.res / max(r_max, f.res))
    yaws = np.arange(-np.pi, np.pi, step_yaw)
    ix, iy, it, bound = _branch_and_bound(f, pts.thinned(cfg.search_points), yaws, cfg)
    if not len(bound):
        return refuse("no free position of the storey fits the first scans")
    # the best leaf of each (separation x separation x separation_yaw) bin, so the leaves scored
    # on all points are spread over the places the scan could be, not packed around one
    xy = np.stack([f.x0 + ix * f.res, f.y0 + iy * f.res], axis=1)
    bins = np.stack(
        [
            *np.floor(xy / cfg.separation).astype(np.int64).T,
            np.floor(yaws[it] / cfg.separation_yaw).astype(np.int64),
        ]
    )
    order = np.lexsort((-bound, *bins))
    first = order[np.r_[True, np.any(np.diff(bins[:, order], axis=1) != 0, axis=0)]]
    top = first[np.argsort(bound[first])[::-1][: cfg.rescore]]
    ix, iy, it = ix[top], iy[top], it[top]
    full = (
        _score(f.likelihood, f.likelihood, ix, iy, it, _Rotated.of(pts, yaws, f.res), cfg.through_weight) / n
    )
    xy = np.stack([f.x0 + ix * f.res, f.y0 + iy * f.res], axis=1)
    best = int(np.argmax(full))
    pose, score = _refine(f, pts, np.array([*xy[best], yaws[it[best]]]), step_yaw, cfg.through_weight)
    apart = (np.hypot(*(xy - xy[best]).T) > cfg.separation) | (
        np.abs(se2.wrap(yaws[it] - yaws[it[best]])) > cfg.separation_yaw
    )
    cand = np.flatnonzero(apart & (full >= cfg.margin * full[best]))
    rival, rival_pose = 0.0, None
    if len(cand):
        j = cand[int(np.argmax(full[cand]))]
        rival_pose, rival = _refine(f, pts, np.array([*xy[j], yaws[it[j]]]), step_yaw, cfg.through_weight)
    if score >= cfg.min_score:
        cands[:] = _distinct(f, pts, xy, yaws[it], full, pose, step_yaw, cfg)
    if score < cfg.min_score:
        return refuse(
            f"the first scans fit the map nowhere (best mean likelihood {score:.2f} < {cfg.min_score}; "
            f"at x={pose[0]:.2f} y={pose[1]:.2f})",
            score,
        )
    if rival >= cfg.margin * score:
        return refuse(
            f"the first scans fit two places alike (x={pose[0]:.2f} y={pose[1]:.2f} yaw={pose[2]:.2f} scores "
            f"{score:.3f}, x={rival_pose[0]:.2f} y={rival_pose[1]:.2f} yaw={rival_pose[2]:.2f} scores {rival:.3f}): "
            "the storey is symmetric here; give --initial-pose X Y YAW",
            score,
            rival,
            rival_pose,
        )
    return GlobalResult(
        pose,
        f"found x={pose[0]:.2f} y={pose[1]:.2f} yaw={pose[2]:.3f} (score {score:.3f}, best rival {rival:.3f})",
        score,
        rival,
        rival_pose,
        time.process_time() - c0,
        n,
        tuple(cands),
    )


def _distinct(f: Field, pts: ScanPoints, xy, yaw, full, best: np.ndarray, step_yaw: float, cfg: GlobalConfig):
    """The refined best pose and, best first, the other leaves scoring ``candidate_margin`` of
    the best that lie ``separation`` (or ``separation_yaw``) from every one taken before."""
    out = [best]
    for j in np.argsort(full)[::-1]:
        if full[j] < cfg.candidate_margin * full.max() or len(out) >= cfg.candidates:
            break
        apart = all(
            np.hypot(*(xy[j] - p[:2])) > cfg.separation or abs(se2.wrap(yaw[j] - p[2])) > cfg.separation_yaw
            for p in out
        )
        if apart:
            out.append(_refine(f, pts, np.array([*xy[j], yaw[j]]), step_yaw, cfg.through_weight)[0])
    return out


def fit_score(f: Field, pts: ScanPoints, pose: np.ndarray, weight: float) -> float:
    """Mean likelihood per hit of ``pts`` (base frame) seen from ``pose``, less ``weight`` x
    that of the points the beams passed through: the search's own score at one pose."""
    if not len(pts.hits):
        return 0.0
    p = np.asarray(pose, float)[None, :]
    return float((_field_at(f, pts.hits, p) - weight * _field_at(f, pts.through, p))[0] / len(pts.hits))


def _children(ix, iy, it, half: int, free: np.ndarray):
    """The four sub-blocks (side ``half``) of each node that still hold free space."""
    dx = np.array([0, half, 0, half])
    dy = np.array([0, 0, half, half])
    cx = (ix[:, None] + dx).ravel()
    cy = (iy[:, None] + dy).ravel()
    ct = np.repeat(it, 4)
    ok = (cx < free.shape[1]) & (cy < free.shape[0])
    cx, cy, ct = cx[ok], cy[ok], ct[ok]
    ok = free[cy, cx] > 0
    return cx[ok], cy[ok], ct[ok]


def first_scans(scans: Iterable[Scan], cfg: GlobalConfig) -> list[Scan]:
    """The scans of the first ``window_distance`` metres (or ``window_angle`` radians, or
    ``window_scans`` scans) of odometry, every ``window_stride``-th."""
    out: list[Scan] = []
    for i, s in enumerate(scans):
        if out:
            d = se2.between(out[0].odom, s.odom)
            if (
                np.hypot(d[0], d[1]) > cfg.window_distance
                or abs(d[2]) > cfg.window_angle
                or i >= cfg.window_scans
            ):
                break
        if i % cfg.window_stride == 0:
            out.append(s)
    return out


def global_localise(
    features: list[MapFeature], scans: list[Scan], sensor: Sensor, cfg: GlobalConfig
) -> GlobalResult:
    """The pose of the first scan from the map alone, or a refusal saying why."""
    c0 = time.process_time()
    f = likelihood_field([x for x in features if x.perceivable], cfg)
    r = search(f, first_points(scans, sensor, cfg), cfg)
    return GlobalResult(r.pose, r.reason, r.score, r.rival, r.rival_pose, time.process_time() - c0, r.points)
