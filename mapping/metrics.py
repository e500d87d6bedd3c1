"""Trajectory and map quality figures: ATE against ground truth (simulation), a Kümmerle-style
relation error against a *reference* trajectory (the corrected CARMEN logs: a SLAM result, not
surveyed truth), and map crispness as the number of occupied cells the same returns fill."""

from __future__ import annotations

import numpy as np

from bimloc.core import se2
from bimloc.mapping.scans import ScanSequence


def trajectory_error(est: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """ATE with the estimate put into truth's frame by the first pose (no fit that could hide
    drift), plus the mean error of consecutive relative motions (m, deg)."""
    align = se2.compose(truth[0], se2.inverse(est[0]))
    e = se2.compose(np.broadcast_to(align, est.shape), est)
    d = np.hypot(*(e[:, :2] - truth[:, :2]).T)
    rel = relation_error(est, truth, consecutive_pairs(len(est)))
    return {"ate_rmse_m": float(np.sqrt(np.mean(d**2))), "ate_max_m": float(d.max()), **rel}


def consecutive_pairs(n: int) -> np.ndarray:
    """Index pairs of each pose and the next, for a relation error over successive poses."""
    return np.stack([np.arange(n - 1), np.arange(1, n)], 1)


def random_pairs(n: int, count: int, seed: int = 0) -> np.ndarray:
    """Up to ``count`` random index pairs (i < j) from ``n`` poses, the same for a given ``seed``."""
    p = np.sort(np.random.default_rng(seed).integers(0, n, (count, 2)), 1)
    return p[p[:, 0] < p[:, 1]]


def relation_error(est: np.ndarray, ref: np.ndarray, pairs: np.ndarray) -> dict[str, float]:
    """Mean translational (m) and rotational (deg) error of the relative poses over ``pairs``,
    as in Kümmerle et al. 2009, here with pairs we choose (their relation files are absent)."""
    if not len(pairs):
        return {"rel_trans_m": 0.0, "rel_rot_deg": 0.0}
    a = se2.between(est[pairs[:, 0]], est[pairs[:, 1]])
    b = se2.between(ref[pairs[:, 0]], ref[pairs[:, 1]])
    e = se2.between(b, a)
    return {
        "rel_trans_m": float(np.hypot(e[:, 0], e[:, 1]).mean()),
        "rel_rot_deg": float(np.degrees(np.abs(e[:, 2])).mean()),
    }


def occupied_cells(
    seq: ScanSequence, poses: np.ndarray, resolution: float = 0.05, max_range: float = 15.0
) -> int:
    """Cells hit by the returns placed with ``poses``: a blurred or doubled map fills more."""
    pts = np.concatenate([se2.from_frame(p, seq.points(i, max_range)) for i, p in enumerate(poses)])
    return len(np.unique(np.floor(pts / resolution).astype(np.int64), axis=0))
