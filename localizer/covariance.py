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
from bimloc.core.files import check_writable, data_lines, partial_path, write_atomic
from bimloc.core.tum import tum_header, tum_lines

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
    return write_atomic(path, HEADER + covariance_lines(times, covs))


def covariance_lines(times: np.ndarray, covs: np.ndarray) -> str:
    """The data lines of (n,) times and (n, 3, 3) covariances, as :func:`write_covariances`
    writes them."""
    rows = np.asarray(covs, float)[:, _UPPER[0], _UPPER[1]]
    return "".join(
        f"{t:.9f} " + " ".join(f"{c:.6e}" for c in row) + "\n"
        for t, row in zip(np.asarray(times, float), rows, strict=True)
    )


class TrajectoryStream:
    """A trajectory (TUM) and its covariances (``.cov`` beside it) written a pose at a time, so
    a run that goes on for hours keeps none of its poses in memory. Both go to partial files
    beside their paths and are renamed into place by :meth:`close`, as :func:`write_tum` and
    :func:`write_covariances` write theirs: a reader never sees half a file, and the lines are
    the same as theirs. ``close`` with no pose written leaves no file."""

    def __init__(self, path: str | Path) -> None:
        self.paths = (Path(path), covariance_path(path))
        check_writable(*self.paths)
        self.count = 0
        self._partial = [partial_path(p) for p in self.paths]
        try:
            for p in self.paths:
                p.parent.mkdir(parents=True, exist_ok=True)
            self._files = [open(p, "w", encoding="utf-8") for p in self._partial]  # noqa: SIM115
        except OSError as exc:
            raise BimlocError(f"cannot write the file ({exc.strerror or exc})", self.paths[0]) from None
        self._files[0].write(tum_header())
        self._files[1].write(HEADER)

    def add(self, t: float, pose: np.ndarray, cov: np.ndarray | None) -> None:
        """One pose at ``t`` (s): x, y (m), yaw (rad), storey frame; ``cov`` its 3 x 3
        covariance (None: not known, written as nan)."""
        c = np.full((3, 3), np.nan) if cov is None else cov
        self._files[0].write(tum_lines(np.array([t]), np.asarray(pose, float)[None]))
        self._files[1].write(covariance_lines(np.array([t]), np.asarray(c, float)[None]))
        self.count += 1

    def close(self) -> None:
        for f in self._files:
            f.close()
        for part, p in zip(self._partial, self.paths, strict=True):
            if self.count:
                part.replace(p)
            else:
                part.unlink(missing_ok=True)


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
