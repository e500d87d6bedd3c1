"""2D scan matching: point-to-line ICP (Gauss-Newton, Huber weights, shrinking correspondence
gate) against a reference cloud with PCA normals, and a coarse correlative search for starts
too far off for ICP (loop closures, bad odometry). Everything is vectorised over points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from bimloc.core import se2
from bimloc.mapping.config import MatchConfig


@dataclass(frozen=True)
class Reference:
    """A cloud to match against, with its k-d tree and unit normals (rows of NaN where the
    neighbourhood is not line-like, e.g. isolated points)."""

    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree

    @classmethod
    def build(cls, points: np.ndarray, k: int = 5, voxel: float = 0.0) -> Reference:
        if voxel > 0 and len(points):
            points = voxel_filter(points, voxel)
        tree = cKDTree(points)
        return cls(points, normals(points, tree, k), tree)


@dataclass(frozen=True)
class Match:
    pose: np.ndarray  # (3,) source frame in the reference frame
    information: np.ndarray  # (3, 3) for the pose-graph edge (x, y, yaw order)
    inlier_ratio: float  # share of source points within the final gate of a line-like reference point
    rmse: float  # point-to-line RMS of the inliers (m)
    iterations: int
    # (2, 2) sum of n n^T over the inliers' reference normals: its eigenvalue along a direction
    # is how many points pin the translation there (a corridor's axis: a handful, door jambs)
    support: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    # share of source points within the final gate of any reference point: furniture, clutter
    # and corners have no line-like neighbourhood, so they cannot pull the point-to-line fit,
    # but where they land on the reference they agree with the match as much as a wall does
    overlap: float = 0.0

    def good(self, cfg: MatchConfig) -> bool:
        return self.inlier_ratio >= cfg.min_inlier_ratio and self.rmse <= cfg.max_rmse

    def consistent(self, cfg: MatchConfig) -> bool:
        """:meth:`good`, counting every source point that lands on the reference (``overlap``):
        in a furnished room half the reference has no normal, and a right match would fail
        :meth:`good` for points it places exactly on the chairs."""
        return self.overlap >= cfg.min_inlier_ratio and self.rmse <= cfg.max_rmse


def voxel_filter(points: np.ndarray, voxel: float) -> np.ndarray:
    """The centroid of the points in each voxel: keeps density even so dense near-range returns
    do not outvote far walls. (Keeping the *first* point per voxel biased rotations: the first
    point in scan order sits on the same side of every voxel.)"""
    if not len(points):
        return points
    key = np.floor(points / voxel).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.ravel()
    n = np.bincount(inv)
    c = np.stack([np.bincount(inv, points[:, 0]), np.bincount(inv, points[:, 1])], 1) / n[:, None]
    return c[np.argsort(first)]


def normals(points: np.ndarray, tree: cKDTree, k: int) -> np.ndarray:
    n = len(points)
    out = np.full((n, 2), np.nan)
    if n < 3:
        return out
    k = min(k, n)
    dist, idx = tree.query(points, k=k)
    nb = points[idx]  # (n, k, 2)
    ok = dist[:, -1] < 1.0  # a neighbourhood wider than this is not one surface
    c = nb - nb.mean(axis=1, keepdims=True)
    sxx = (c[..., 0] ** 2).sum(1)
    syy = (c[..., 1] ** 2).sum(1)
    sxy = (c[..., 0] * c[..., 1]).sum(1)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # direction of the largest spread
    tr = sxx + syy
    det = sxx * syy - sxy**2
    lam_small = tr / 2 - np.sqrt(np.maximum(tr**2 / 4 - det, 0))
    flat = lam_small <= 0.15 * np.maximum(tr, 1e-12)  # line-like neighbourhood
    good = ok & flat
    out[good, 0] = -np.sin(theta[good])
    out[good, 1] = np.cos(theta[good])
    return out


def icp(
    src: np.ndarray,
    ref: Reference,
    init: np.ndarray,
    cfg: MatchConfig,
    prior: tuple[np.ndarray, np.ndarray] | None = None,
) -> Match:
    """Point-to-line ICP of ``src`` (source frame) onto ``ref``, starting at ``init``.

    ``prior = (pose, information)`` adds a translation prior ((2, 2) information in 1/m²,
    reference frame) towards ``pose`` to the normal equations, as Cartographer's scan matcher weighs the predicted pose: along a
    direction the scans barely fix (a corridor's axis) the prior holds the estimate, elsewhere
    the scans win. The returned information is the scans' alone (the prior is odometry, which
    the pose graph already has as its own edge)."""
    pose = np.asarray(init, float).copy()
    P = np.zeros((3, 3))
    if prior is not None:
        # in the units of H (residuals in m, per-point variance min_sigma² x correlation)
        P[:2, :2] = cfg.min_sigma**2 * cfg.correlation * np.asarray(prior[1], float)
    gates = np.geomspace(cfg.gate_start, cfg.gate_end, cfg.gate_steps)
    valid = np.isfinite(ref.normals[:, 0])
    H = np.zeros((3, 3))
    it = 0
    inl = np.zeros(len(src), bool)
    near = inl
    r = np.zeros(0)
    for gate in gates:
        for _ in range(cfg.iterations):
            it += 1
            c, s = np.cos(pose[2]), np.sin(pose[2])
            p = src @ np.array([[c, s], [-s, c]]) + pose[:2]
            d, j = ref.tree.query(p, k=1, distance_upper_bound=gate)
            near = np.isfinite(d)
            inl = near.copy()
            inl[inl] &= valid[j[inl]]
            if inl.sum() < 6:
                return Match(pose, np.zeros((3, 3)), 0.0, np.inf, it)
            n = ref.normals[j[inl]]
            q = ref.points[j[inl]]
            pi = p[inl]
            r = ((pi - q) * n).sum(1)
            sp = src[inl]
            dpx = -s * sp[:, 0] - c * sp[:, 1]
            dpy = c * sp[:, 0] - s * sp[:, 1]
            J = np.stack([n[:, 0], n[:, 1], n[:, 0] * dpx + n[:, 1] * dpy], axis=1)
            k = cfg.huber * gate
            w = np.where(np.abs(r) <= k, 1.0, k / np.maximum(np.abs(r), 1e-12))
            H = (J * w[:, None]).T @ J
            g = (J * w[:, None]).T @ r
            try:
                pull = P @ (pose - prior[0]) if prior is not None else 0.0
                delta = -np.linalg.solve(H + P + 1e-9 * np.eye(3), g + pull)
            except np.linalg.LinAlgError:
                break
            # Trust region: a Gauss-Newton step in a weakly constrained direction (a corridor's
            # axis) can leap past the true minimum onto repeating structure (door jambs) and
            # converge there; bounded steps walk, so the nearest minimum wins.
            delta *= min(
                1.0,
                cfg.max_step * gate / max(np.hypot(delta[0], delta[1]), 1e-12),
                cfg.max_step_yaw / max(abs(delta[2]), 1e-12),
            )
            pose = pose + delta
            pose[2] = se2.wrap(pose[2])
            if np.abs(delta[:2]).max() < 1e-4 and abs(delta[2]) < 1e-4:
                break
    rmse = float(np.sqrt(np.mean(r**2))) if len(r) else np.inf
    sigma = max(rmse, cfg.min_sigma)
    # Neighbouring beams are not independent: discount the point count before trusting H.
    info = H / (sigma**2 * cfg.correlation)
    nrm = ref.normals[j[inl]] if inl.any() else np.zeros((0, 2))
    return Match(pose, info, float(inl.mean()), rmse, it, nrm.T @ nrm, float(near.mean()))


def likelihood_field(points: np.ndarray, res: float, pad: float, sigma: float):
    """A smoothed hit map of the reference for correlative search: exp(-d²/2σ²) on a grid."""
    lo = points.min(0) - pad
    shape = np.ceil((points.max(0) + pad - lo) / res).astype(int) + 1
    occ = np.ones(shape, bool)
    ij = np.floor((points - lo) / res).astype(int)
    occ[ij[:, 0], ij[:, 1]] = False
    d = distance_transform_edt(occ) * res
    return np.exp(-0.5 * (d / sigma) ** 2), lo


def correlative(
    src: np.ndarray, ref_points: np.ndarray, init: np.ndarray, lin: float, ang: float, cfg: MatchConfig
) -> tuple[np.ndarray, float]:
    """Exhaustive search over a box of poses around ``init``: the best pose and its mean score
    (0..1). Slow but not fooled by a start outside ICP's basin."""
    res = max(cfg.search_res, lin / 25)  # wide boxes are searched coarser; ICP refines
    field, lo = likelihood_field(ref_points, res, lin + 1.0, max(cfg.search_sigma, res))
    if len(src) > cfg.search_points:
        src = src[np.linspace(0, len(src) - 1, cfg.search_points).astype(int)]
    # translations are whole cells, so each rotation needs one floor() and integer adds only
    k = np.arange(-round(lin / res), round(lin / res) + 1)
    K = np.stack(np.meshgrid(k, k, indexing="ij"), -1).reshape(-1, 2)
    W, H = field.shape
    flat = field.astype(np.float32).ravel()
    best = (-1.0, init)
    for dth in np.arange(-ang, ang + 1e-9, cfg.search_ang_res):
        th = init[2] + dth
        c, s = np.cos(th), np.sin(th)
        base = np.floor((src @ np.array([[c, s], [-s, c]]) + init[:2] - lo) / res).astype(np.int64)
        i = np.clip(base[None, :, 0] + K[:, None, 0], 0, W - 1)
        j = np.clip(base[None, :, 1] + K[:, None, 1], 0, H - 1)
        score = flat[i * H + j].mean(1)
        b = int(np.argmax(score))
        if score[b] > best[0]:
            best = (
                float(score[b]),
                np.array([init[0] + K[b, 0] * res, init[1] + K[b, 1] * res, se2.wrap(th)]),
            )
    return best[1], best[0]


def match(
    src: np.ndarray, ref: Reference, init: np.ndarray, cfg: MatchConfig, lin: float = 0.0, ang: float = 0.0
) -> Match:
    """ICP from ``init``; if that is not good and a search box is given, a correlative search
    first and ICP from its best pose."""
    m = icp(src, ref, init, cfg)
    if m.good(cfg) or (lin <= 0 and ang <= 0):
        return m
    start, _ = correlative(src, ref.points, np.asarray(init, float), lin, ang, cfg)
    m2 = icp(src, ref, start, cfg)
    return m2 if (m2.inlier_ratio, -m2.rmse) > (m.inlier_ratio, -m.rmse) else m
