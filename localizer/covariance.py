"""How sure the localizer is of each pose: the keyframe's marginal covariance (GTSAM Marginals
over the horizon), carried to the scans between keyframes by the odometry's own noise, and
written beside the TUM trajectory.

File format (``covariance_path``: ``est.tum`` -> ``est.cov``), one line per pose of the TUM
file, same times, storey frame::

    # t cxx cxy cxyaw cyy cyyaw cyawyaw
    1700000000.025000000 1.2e-05 -3.1e-07 2.2e-07 4.0e-05 1.1e-06 9.8e-07

the upper triangle of the 3 x 3 covariance of (x, y, yaw) in m^2, m rad and rad^2 (``nan``
where the solver could not give one). A pose is *degenerate* where the largest position
standard deviation exceeds ``horizon.degenerate_sigma``: nothing in view fixes that direction
(a featureless corridor along its length; a corridor whose only wall may have moved across it),
so the pose there is the odometry's guess, and the file says so instead of a confident pose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bimloc.core.errors import BimlocError
from bimloc.core.files import data_lines, write_atomic

_UPPER = np.triu_indices(3)
HEADER = "# t cxx cxy cxyaw cyy cyyaw cyawyaw  (storey frame; m^2, m rad, rad^2)\n"


def propagate(pose0: np.ndarray, cov0: np.ndarray, delta: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """Covariance (storey frame) of ``pose0 (+) delta``: ``cov0`` moved with the pose, plus the
    odometry noise of ``delta`` (``sigmas``: along, across the motion, yaw)."""
    c, s = np.cos(pose0[2]), np.sin(pose0[2])
    dx, dy = c * delta[0] - s * delta[1], s * delta[0] + c * delta[1]
    J = np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return J @ cov0 @ J.T + (R * np.asarray(sigmas) ** 2) @ R.T  # R diag(sigmas^2) R^T


def principal(cov: np.ndarray) -> tuple[float, float, float]:
    """(largest position sigma (m), its direction in the storey frame (rad), smallest sigma)."""
    if not np.all(np.isfinite(cov)):
        return float("inf"), float("nan"), float("inf")
    w, v = np.linalg.eigh(cov[:2, :2])
    w = np.maximum(w, 0.0)
    return float(np.sqrt(w[1])), float(np.arctan2(v[1, 1], v[0, 1])), float(np.sqrt(w[0]))


def covariance_path(trajectory: str | Path) -> Path:
    """Where the covariances of a TUM trajectory go: beside it, suffix ``.cov``."""
    return Path(trajectory).with_suffix(".cov")


def write_covariances(path: str | Path, times: np.ndarray, covs: np.ndarray) -> Path:
    """(n,) times and (n, 3, 3) covariances; written beside and renamed, never half a file."""
    rows = np.asarray(covs, float)[:, _UPPER[0], _UPPER[1]]
    body = "".join(
        f"{t:.9f} " + " ".join(f"{c:.6e}" for c in row) + "\n"
        for t, row in zip(np.asarray(times, float), rows, strict=True)
    )
    return write_atomic(path, HEADER + body)


def read_covariances(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(times, covariances (n, 3, 3)) from a file ``write_covariances`` wrote."""
    p = Path(path)
    rows = []
    for k, s in data_lines(p, "covariance file"):
        try:
            vals = [float(x) for x in s.split()]
        except ValueError:
            raise BimlocError(f"line {k}: expected 't cxx cxy cxyaw cyy cyyaw cyawyaw'", p) from None
        if len(vals) != 7:
            raise BimlocError(f"line {k}: expected 7 numbers, found {len(vals)}", p)
        rows.append(vals)
    a = np.array(rows).reshape(-1, 7)
    covs = np.zeros((len(a), 3, 3))
    covs[:, _UPPER[0], _UPPER[1]] = a[:, 1:]
    covs[:, _UPPER[1], _UPPER[0]] = a[:, 1:]
    return a[:, 0], covs
