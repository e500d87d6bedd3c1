"""Trajectory accuracy: ATE (no alignment: both trajectories are in the storey frame) and RPE,
with TUM files (``t x y z qx qy qz qw``) that also open in evo."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bimloc.errors import BimlocError
from bimloc.localizer import se2


def write_tum(path: str | Path, times: np.ndarray, poses: np.ndarray) -> None:
    half = np.asarray(poses)[:, 2] / 2
    lines = [
        f"{t:.6f} {x:.6f} {y:.6f} 0 0 0 {np.sin(h):.9f} {np.cos(h):.9f}"
        for t, (x, y, _), h in zip(times, poses, half, strict=True)
    ]
    Path(path).write_text("\n".join(lines) + "\n")


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(times, poses (n, 3)) from a TUM file; comments and blank lines are skipped."""
    p = Path(path)
    if not p.exists():
        raise BimlocError("trajectory file not found", p)
    rows = []
    for k, line in enumerate(p.read_text().splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        try:
            t, x, y, _z, qx, qy, qz, qw = map(float, parts[:8])
        except ValueError:
            raise BimlocError(f"line {k}: expected 't x y z qx qy qz qw'", p) from None
        rows.append((t, x, y, np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))))
    if not rows:
        raise BimlocError("no poses in trajectory file", p)
    a = np.array(rows)
    return a[:, 0], a[:, 1:]


@dataclass(frozen=True)
class Accuracy:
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
