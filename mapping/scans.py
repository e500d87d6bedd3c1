"""A recording as the mapper needs it, whatever it was read from (CARMEN log, ROS bag, the
simulator): scans, the odometry at each scan, and optionally a reference trajectory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bimloc.core import se2


@dataclass(frozen=True)
class ScanSequence:
    stamps: np.ndarray  # (N,) seconds (may be coarse: CARMEN prints 6 digits)
    odom: np.ndarray  # (N, 3) base pose in the odometry frame at each scan (raw, drifting)
    ranges: np.ndarray  # (N, B) metres; np.inf where the beam gave no return
    angles: np.ndarray  # (B,) bearing of each beam in the laser frame
    laser: np.ndarray  # (3,) laser mount in the base frame
    max_range: float
    reference: np.ndarray | None = None  # (N, 3) corrected log poses or simulator truth
    source: str = ""

    def __len__(self) -> int:
        return len(self.stamps)

    def points(self, i: int, max_range: float | None = None) -> np.ndarray:
        """Valid endpoints of scan i in the base frame (M, 2)."""
        r = self.ranges[i]
        lim = self.max_range if max_range is None else min(max_range, self.max_range)
        ok = np.isfinite(r) & (r > 0.05) & (r < lim)
        a = self.angles[ok] + self.laser[2]
        p = np.stack([r[ok] * np.cos(a), r[ok] * np.sin(a)], axis=1)
        return p + self.laser[:2]

    def subset(self, idx: np.ndarray) -> ScanSequence:
        idx = np.asarray(idx)
        ref = None if self.reference is None else self.reference[idx]
        return ScanSequence(
            self.stamps[idx],
            self.odom[idx],
            self.ranges[idx],
            self.angles,
            self.laser,
            self.max_range,
            ref,
            self.source,
        )

    def keyframes(self, min_move: float, min_turn: float) -> np.ndarray:
        """Indices of scans after the robot moved or turned enough (by odometry): mapping
        every scan of a robot standing still adds time, not information."""
        keep = [0]
        for i in range(1, len(self)):
            d = se2.between(self.odom[keep[-1]], self.odom[i])
            if np.hypot(d[0], d[1]) >= min_move or abs(d[2]) >= min_turn:
                keep.append(i)
        return np.asarray(keep)
