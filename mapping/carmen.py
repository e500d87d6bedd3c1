"""CARMEN log reader (FLASER + ODOM lines), for the classic SLAM benchmark logs.

The benchmark's ``*-corrected.log`` files carry the CORRECTED pose in every FLASER line (in both
its laser-pose and odometry fields) and echo it once more as an ODOM line stamped 0 right after
the scan; the other ODOM lines are the raw wheel odometry. So the mapper takes odometry from the
last raw ODOM line before each scan (file order: csail's stamps have only 6 significant digits)
and keeps the FLASER pose only as a *reference* trajectory (a SLAM result, not surveyed truth).
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from bimloc.core.errors import BimlocError
from bimloc.mapping.scans import ScanSequence


def _open(path: Path):
    return gzip.open(path, "rt") if path.suffix == ".gz" else open(path)


def bearings(n: int) -> np.ndarray:
    """Old FLASER messages have no FOV field: 180° is the convention (1° for 180 beams, 0.5° for
    360, and 361 beams reach both ends)."""
    step = np.pi / (n if n % 2 == 0 else n - 1)
    return -np.pi / 2 + step * np.arange(n)


def read_carmen(path: str | Path, max_range: float = 40.0, odometry: str = "odom") -> ScanSequence:
    """Scans of a CARMEN log. ``odometry='odom'`` uses raw ODOM lines; ``'flaser'`` the FLASER
    line's own odometry fields (which, in the corrected logs, are the corrected pose)."""
    path = Path(path)
    if not path.is_file():
        raise BimlocError("no such CARMEN log", path)
    stamps, odom, ranges, ref = [], [], [], []
    last_odom: list[float] | None = None
    prev_pose: list[float] | None = None
    n_beams = None
    try:
        with _open(path) as fh:
            for lineno, line in enumerate(fh, 1):
                parts = line.split()
                if not parts:
                    continue
                tag = parts[0]
                if tag == "ODOM" and len(parts) >= 4:
                    pose = [float(v) for v in parts[1:4]]
                    if pose == prev_pose:  # the corrected pose echoed after a scan
                        prev_pose = None
                        continue
                    last_odom = pose
                elif tag == "FLASER":
                    n = int(parts[1])
                    if len(parts) < n + 9:
                        raise BimlocError(f"line {lineno}: FLASER with {n} beams is truncated", path)
                    if n_beams is None:
                        n_beams = n
                    elif n != n_beams:
                        raise BimlocError(f"line {lineno}: beam count changed ({n_beams} -> {n})", path)
                    vals = [float(v) for v in parts[2 : n + 8]]
                    pose = vals[n : n + 3]
                    fl_odom = vals[n + 3 : n + 6]
                    use = fl_odom if odometry == "flaser" else last_odom
                    if use is None:  # no odometry before the first scan yet: skip the scan
                        continue
                    ranges.append(vals[:n])
                    ref.append(pose)
                    odom.append(use)
                    stamps.append(float(parts[n + 8]))
                    prev_pose = pose
    except (ValueError, IndexError) as exc:
        raise BimlocError(f"not a CARMEN log ({exc})", path) from None
    except (OSError, EOFError) as exc:
        raise BimlocError(f"cannot read: {exc}", path) from None
    if not ranges:
        raise BimlocError("no FLASER scans with odometry in the log", path)
    r = np.asarray(ranges, float)
    r[(r >= max_range) | (r <= 0.0)] = np.inf
    return ScanSequence(
        stamps=np.asarray(stamps),
        odom=np.asarray(odom, float),
        ranges=r,
        angles=bearings(n_beams or r.shape[1]),
        laser=np.zeros(3),
        max_range=max_range,
        reference=np.asarray(ref, float),
        source=str(path),
    )
