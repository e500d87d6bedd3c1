"""Trajectory accuracy: ATE (no alignment: both trajectories are in the storey frame) and RPE.
Trajectories come and go as TUM files (:mod:`bimloc.core.tum`), which also open in evo."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from bimloc.core import se2
from bimloc.core.errors import BimlocError


@dataclass(frozen=True)
class Accuracy:
    """A trajectory against its ground truth: absolute error (RMSE, max, 95th percentile, m), heading
    error (RMSE, rad) and relative error per ``rpe_delta`` metres driven (m), over ``poses`` poses."""

    poses: int
    ate_rmse: float  # m
    ate_max: float
    ate_p95: float
    yaw_rmse: float  # rad
    rpe_rmse: float  # m translation error per ``rpe_delta`` metres driven
    rpe_delta: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _truth_at(t_truth: np.ndarray, truth: np.ndarray, t: np.ndarray) -> np.ndarray:
    yaw = np.unwrap(truth[:, 2])
    return np.stack(
        [np.interp(t, t_truth, truth[:, 0]), np.interp(t, t_truth, truth[:, 1]), np.interp(t, t_truth, yaw)],
        axis=1,
    )


def accuracy(
    t_truth: np.ndarray, truth: np.ndarray, t_est: np.ndarray, est: np.ndarray, rpe_delta: float = 1.0
) -> Accuracy:
    """Errors of ``est`` against ``truth`` interpolated at the estimate's stamps (estimates
    outside the truth's time span are ignored)."""
    inside = (t_est >= t_truth[0] - 1e-6) & (t_est <= t_truth[-1] + 1e-6)
    if not inside.any():
        raise BimlocError("the trajectories do not overlap in time")
    t, e = t_est[inside], est[inside]
    g = _truth_at(t_truth, truth, t)
    err = np.hypot(*(e[:, :2] - g[:, :2]).T)
    dyaw = se2.wrap(e[:, 2] - g[:, 2])
    # RPE over pairs rpe_delta metres apart along the true path
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(g[:, :2], axis=0).T))])
    j = np.searchsorted(s, s + rpe_delta)
    ok = j < len(s)
    rpe = [
        np.hypot(*(se2.between(e[i], e[k])[:2] - se2.between(g[i], g[k])[:2]))
        for i, k in zip(np.flatnonzero(ok), j[ok], strict=True)
    ]
    return Accuracy(
        poses=len(t),
        ate_rmse=float(np.sqrt(np.mean(err**2))),
        ate_max=float(err.max()),
        ate_p95=float(np.percentile(err, 95)),
        yaw_rmse=float(np.sqrt(np.mean(dyaw**2))),
        rpe_rmse=float(np.sqrt(np.mean(np.square(rpe)))) if rpe else float("nan"),
        rpe_delta=rpe_delta,
    )
