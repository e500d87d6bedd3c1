"""A recording as the mapper needs it, whatever it was read from (CARMEN log, ROS bag, the
simulator): scans, the odometry at each scan, and optionally a reference trajectory.

A spinning scanner measures its beams one after another while the robot moves: a scan taken
turning at 0.6 rad/s is sheared by a third of a degree over its sweep, and matched as if it were
instantaneous it gives the heading a bias that adds up along the drive. Where the recording
says when each beam was measured (``beam_time``) and the odometry gives the base's velocity
(``twist``), each return is put where the base was at the stamp (de-skewing)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bimloc.core import se2


@dataclass(frozen=True)
class ScanSequence:
    """A recording's scans with their odometry, whatever it came from (a bag, a CARMEN log): the
    one input of the SLAM front end. Ranges in metres, bearings in the laser frame, poses (x, y
    m, yaw rad)."""

    stamps: np.ndarray  # (N,) seconds (may be coarse: CARMEN prints 6 digits)
    odom: np.ndarray  # (N, 3) base pose in the odometry frame at each scan (raw, drifting)
    ranges: np.ndarray  # (N, B) metres; np.inf where the beam gave no return
    angles: np.ndarray  # (B,) bearing of each beam in the laser frame
    laser: np.ndarray  # (3,) laser mount in the base frame
    max_range: float
    reference: np.ndarray | None = None  # (N, 3) corrected log poses or simulator truth
    source: str = ""
    beam_time: np.ndarray | None = None  # (B,) s after the stamp each beam is measured; None: all at once
    twist: np.ndarray | None = None  # (N, 3) base velocity at each scan (m/s, m/s, rad/s; base frame)

    def __len__(self) -> int:
        return len(self.stamps)

    def motion(self, i: int) -> np.ndarray | None:
        """(B, 3) base pose when each beam of scan i was measured, in the base frame at the
        stamp (constant velocity over the sweep); None if the scan is instantaneous."""
        if self.beam_time is None or self.twist is None:
            return None
        return self.twist[i][None, :] * self.beam_time[:, None]

    def beam_origins(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Laser position (B, 2) and beam direction (B,) of every beam of scan i, base frame at
        the stamp."""
        m = self.motion(i)
        if m is None:
            return np.broadcast_to(self.laser[:2], (len(self.angles), 2)), self.angles + self.laser[2]
        c, s = np.cos(m[:, 2]), np.sin(m[:, 2])
        lx, ly = self.laser[0], self.laser[1]
        origin = np.stack([m[:, 0] + c * lx - s * ly, m[:, 1] + s * lx + c * ly], axis=1)
        return origin, self.angles + self.laser[2] + m[:, 2]

    def points(self, i: int, max_range: float | None = None) -> np.ndarray:
        """Valid endpoints of scan i in the base frame at the stamp (M, 2)."""
        r = self.ranges[i]
        lim = self.max_range if max_range is None else min(max_range, self.max_range)
        ok = np.isfinite(r) & (r > 0.05) & (r < lim)
        o, a = self.beam_origins(i)
        a = a[ok]
        return np.stack([r[ok] * np.cos(a), r[ok] * np.sin(a)], axis=1) + o[ok]

    def subset(self, idx: np.ndarray) -> ScanSequence:
        """The scans at ``idx`` (the sensor description shared)."""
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
            self.beam_time,
            None if self.twist is None else self.twist[idx],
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
