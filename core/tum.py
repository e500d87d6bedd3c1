"""Planar trajectories as TUM files (``t x y z qx qy qz qw``), the format evo reads: one reader
and one writer for the simulator's ground truth and the localizer's estimates."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bimloc.core.errors import BimlocError
from bimloc.core.files import data_lines, write_atomic


def write_tum(path: str | Path, times: np.ndarray, poses: np.ndarray, comment: str = "") -> Path:
    """Write (n,) times and (n, 3) poses; written beside and renamed, so never half a file."""
    return write_atomic(path, tum_header(comment) + tum_lines(times, poses))


def tum_header(comment: str = "") -> str:
    """The first line of a TUM file :func:`write_tum` writes."""
    return f"# t x y z qx qy qz qw{f'  ({comment})' if comment else ''}\n"


def tum_lines(times: np.ndarray, poses: np.ndarray) -> str:
    """The data lines of (n,) times and (n, 3) poses, as :func:`write_tum` writes them (so a
    file written a line at a time reads back the same)."""
    poses = np.asarray(poses, float)
    half = poses[:, 2] / 2
    return "".join(
        f"{t:.9f} {x:.6f} {y:.6f} 0 0 0 {np.sin(h):.9f} {np.cos(h):.9f}\n"
        for t, (x, y, _), h in zip(np.asarray(times, float), poses, half, strict=True)
    )


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(times, poses (n, 3)) from a TUM file; comments and blank lines are skipped."""
    p = Path(path)
    rows = []
    for k, s in data_lines(p, "trajectory file"):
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
