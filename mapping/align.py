"""SLAM map -> storey frame. The map starts in the storey frame through the initial pose (the
first keyframe is placed there); a robust point-to-line fit of the map's static returns to the
modelled surfaces then removes what the initial pose got wrong. Shrinking gates and Huber
weights leave out what does not agree (displaced walls, furniture), so the fit uses only the
features that are where the model says."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import shapely
from scipy.spatial import cKDTree

from bimloc.core import se2
from bimloc.mapping.config import AlignConfig, MatchConfig
from bimloc.mapping.scanmatch import Reference, icp, voxel_filter
from bimloc.mapping.surfaces import surfaces
from bimloc.query.features import MapFeature


@dataclass(frozen=True)
class Alignment:
    """The SLAM map placed on the model: the (x, y, yaw) transform from the SLAM map frame to the
    storey frame, how well the returns agree with modelled surfaces (inlier share, RMSE m,
    points used, margin over the next best offset), and whether the fit is trusted."""

    transform: np.ndarray  # (3,) SLAM map frame -> storey frame
    inlier_ratio: float  # share of static returns within the last gate of a modelled surface
    rmse: float
    points: int
    ok: bool  # enough agreeing returns for a fit; else the initial pose alone is used
    margin: float = float("inf")  # support of the chosen offset over the best one >10 cm away (elements)


def model_segments(features: list[MapFeature]) -> np.ndarray:
    """(S, 4) segments of every wall face and column outline (the surfaces a LiDAR sees)."""
    segs = []
    for f in features:
        if f.kind == "wall_face":
            c = shapely.get_coordinates(f.geometry)
        elif f.kind == "column":
            c = shapely.get_coordinates(f.geometry.exterior)
        else:
            continue
        segs.append(np.hstack([c[:-1], c[1:]]))
    return np.vstack(segs) if segs else np.zeros((0, 4))


def sample_segments(segs: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points every ``step`` along segments, with the unit normal and the segment index of each."""
    d = segs[:, 2:] - segs[:, :2]
    lengths = np.hypot(d[:, 0], d[:, 1])
    ok = lengths > 1e-9
    segs, d, lengths = segs[ok], d[ok], lengths[ok]
    n = np.maximum(np.ceil(lengths / step).astype(int), 1) + 1
    idx = np.repeat(np.arange(len(segs)), n)
    first = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(len(idx)) - first) / (n[idx] - 1)
    pts = segs[idx, :2] + d[idx] * t[:, None]
    u = d / lengths[:, None]
    nrm = np.stack([-u[:, 1], u[:, 0]], 1)[idx]
    return pts, nrm, np.flatnonzero(ok)[idx]


def _icp_about(c: np.ndarray, pts: np.ndarray, moved: Reference, init: np.ndarray, cfg: MatchConfig):
    """:func:`~bimloc.mapping.scanmatch.icp` of ``pts`` onto ``moved`` (the reference already
    moved so that ``c`` is its origin, :func:`model_reference` ``about=c``) with the points moved
    the same way, the pose returned in the original frame. ICP turns the points about the frame's
    origin and bounds each step's translation (its trust region); a storey's origin can lie tens
    of metres from the map, where correcting the initial pose's heading error needs a translation
    of that lever times the angle, which the bounded steps do not reach: about the map's own
    centre rotation and translation are apart."""
    shift = np.array([c[0], c[1], 0.0])
    start = se2.compose(se2.compose(-shift, init), shift)
    m = icp(pts - c, moved, start, cfg)
    return replace(m, pose=se2.compose(se2.compose(shift, m.pose), -shift))


def model_reference(
    features: list[MapFeature], step: float = 0.02, about: np.ndarray | None = None
) -> Reference:
    """The modelled surfaces sampled every ``step`` metres (storey frame, or moved so that the
    point ``about`` is the origin), with their normals and a k-d tree for the fit's
    nearest-surface look-ups."""
    pts, nrm, _ = sample_segments(model_segments(features), step)
    if about is not None:
        pts = pts - about
    return Reference(pts, nrm, cKDTree(pts))


def oriented_samples(
    features: list[MapFeature], step: float = 0.02
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points along every surface, the normal of the side it faces (NaN: either side) and the
    element index of each."""
    surf = surfaces(features)
    index: dict[str, int] = {}
    segs = np.array([[*s.a, *s.b] for s in surf]) if surf else np.zeros((0, 4))
    pts, _, k = sample_segments(segs, step)
    nrm = np.array([s.normal if s.normal is not None else (np.nan, np.nan) for s in surf])[k]
    el = np.array([index.setdefault(s.feature.element, len(index)) for s in surf])[k]
    return pts, nrm, el


def _support(
    pose: np.ndarray,
    pts: np.ndarray,
    dirs: np.ndarray | None,
    tree: cKDTree,
    nrm: np.ndarray,
    element: np.ndarray,
    cfg: AlignConfig,
) -> np.ndarray:
    """Per element, the returns within the gate of it. A return only counts for a surface it
    could have hit: from the side the surface faces."""
    p = se2.from_frame(pose, pts)
    d, j = tree.query(p, k=3, distance_upper_bound=cfg.tight * 2)
    ok = np.isfinite(d)
    jj = np.where(ok, j, 0)
    if dirs is not None:
        c, s = np.cos(pose[2]), np.sin(pose[2])
        dr = dirs @ np.array([[c, s], [-s, c]])
        facing = np.einsum("nk,nmk->nm", dr, nrm[jj])
        ok &= ~(facing >= 0)  # NaN normal (either side) passes
    first = np.argmax(ok, axis=1)
    hit = ok[np.arange(len(p)), first]
    owners = element[jj[np.arange(len(p)), first][hit]]
    return np.bincount(owners, minlength=element.max() + 1)


def align(
    points: np.ndarray,
    features: list[MapFeature],
    cfg: AlignConfig | None = None,
    dirs: np.ndarray | None = None,
) -> Alignment:
    """Rigid transform taking ``points`` (static returns in the SLAM map frame, already placed
    by the initial pose) onto the model's surfaces."""
    cfg = cfg or AlignConfig()
    pts = voxel_filter(points, 0.05) if len(points) else points
    if len(pts) < cfg.min_points or not features:
        return Alignment(np.zeros(3), 0.0, np.inf, len(pts), False)
    c = pts.mean(0)
    ref = model_reference(features, about=c)  # about the map's centre: see _icp_about
    mcfg = replace(
        MatchConfig(),
        gate_start=cfg.gates[0],
        gate_end=cfg.gates[-1],
        gate_steps=len(cfg.gates),
        iterations=cfg.iterations,
        huber=0.5,
    )
    m = _icp_about(c, pts, ref, np.zeros(3), mcfg)
    # Least squares settles between walls that disagree, and a long displaced wall outvotes
    # short correct ones point by point. So the final fit starts from the offset that the most
    # *elements* agree with (each element's support capped), then fits tightly from there.
    spts, snrm, el = oriented_samples(features)
    stree = cKDTree(spts)
    step = max(1, len(points) // 3000)
    sub, sdir = points[::step], (dirs[::step] if dirs is not None else None)
    offs = np.arange(-cfg.search, cfg.search + 1e-9, cfg.search_step)
    cand = m.pose + np.array([[dx, dy, 0.0] for dx in offs for dy in offs])
    # Each element votes with the share of its own best support (at least ``cap`` returns), so
    # every element weighs at most 1 and the score is in elements: a long wall cannot outvote
    # many short ones, and an element fitted fully at one offset and half at another says so
    # (a fixed cap per element saturates: every offset near the right one reached it). A weak
    # prior towards the initial pose breaks ties between groups of elements that agree equally
    # well (a short bag seeing one correct and one displaced wall).
    counts = np.array([_support(p, sub, sdir, stree, snrm, el, cfg) for p in cand], float)
    score = (counts / np.maximum(counts.max(0), cfg.cap)).sum(1)
    score -= cfg.prior * np.hypot(cand[:, 0], cand[:, 1])
    k = int(np.argmax(score))
    far = np.hypot(*(cand[:, :2] - cand[k, :2]).T) > 0.1
    margin = float(score[k] - score[far].max()) if far.any() else float("inf")
    best = (score[k], cand[k])
    fine = replace(mcfg, gate_start=cfg.tight * 2, gate_end=cfg.tight, gate_steps=2, huber=1.0)
    m = _icp_about(c, pts, ref, best[1], fine)
    ok = m.inlier_ratio * len(pts) >= cfg.min_points and np.isfinite(m.rmse)
    t = m.pose if ok else np.zeros(3)
    return Alignment(t, m.inlier_ratio, m.rmse, len(pts), bool(ok), margin)


def apply_alignment(a: Alignment, poses: np.ndarray) -> np.ndarray:
    """``poses`` (SLAM map frame) in the storey frame."""
    return se2.compose(np.broadcast_to(a.transform, poses.shape), poses)
