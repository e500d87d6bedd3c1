"""The SLAM trajectory against the localizer's (``bimloc localize``: BIM-anchored, with wall
offsets), both in the storey frame. Where they differ by more than ``threshold`` one of them is
wrong. Which one is decided per keyframe, by a referee neither of them made: the share of that
keyframe's returns that land on a modelled surface (within ``gate``) when the scan is placed by
each pose. A pose that puts clearly more returns on the walls wins. A tie proves nothing about
which is right (the localizer fits the model by construction, the SLAM's pose the as-built
walls), also where the map's self-check distrusts the SLAM, but it is the SLAM's evidence that
would move or switch off walls: a tie distrusts the SLAM there, and is reported undecided.
Keyframes where the SLAM pose loses or ties are distrusted: their evidence cannot make a wall
absent or displaced; that costs verdicts, never a wall.

A keyframe's tie is its scan's: where the poses differ along a direction no surface in view
constrains, the returns land alike under both. The disagreement itself is the trajectories',
and it runs on from keyframe to keyframe: within a stretch where no keyframe is decided the
other way, a tie takes the verdict of a decided keyframe where the gap between the two poses
stays the same disagreement (within ``threshold`` of that keyframe's, at every keyframe between).

The caller passes the surfaces to score against (:func:`bimloc.mapping.pipeline.referee_surfaces`
leaves out the elements the comparison found displaced or absent): the localizer is pulled onto
the model's surfaces, so where the building departs from the model a model-fit referee sides
with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bimloc.core import se2
from bimloc.mapping.align import model_reference
from bimloc.mapping.scans import ScanSequence
from bimloc.query.features import MapFeature


@dataclass(frozen=True)
class CrossCheck:
    threshold: float  # m
    compared: int  # keyframes within the localizer's time span
    gap: np.ndarray  # (K,) position difference per keyframe (m); NaN outside the span
    slam_wrong: np.ndarray  # (K,) bool: disagreeing, and the referee sides with the localizer
    localizer_wrong: np.ndarray  # (K,) bool
    undecided: np.ndarray  # (K,) bool: disagreeing, and the model fits both poses alike
    intervals: list[dict] = field(default_factory=list)
    # (K,) bool: ties that took their stretch's verdict (counted in slam_wrong / localizer_wrong)
    carried: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    @property
    def distrusted(self) -> np.ndarray:
        """Keyframes whose SLAM evidence must not judge a wall: lost or tied with the localizer."""
        return self.slam_wrong | self.undecided

    def summary(self) -> str:
        n = int(np.nansum(self.gap > self.threshold))
        return (
            f"SLAM vs localizer: {n} of {self.compared} keyframes differ by more than "
            f"{self.threshold * 100:.0f} cm ({len(self.intervals)} stretches; SLAM judged wrong at "
            f"{int(self.slam_wrong.sum())}, the localizer at {int(self.localizer_wrong.sum())} ("
            f"{int(self.carried.sum())} ties given their stretch's verdict), "
            f"undecided at {n - int(self.slam_wrong.sum()) - int(self.localizer_wrong.sum())})"
        )


def interpolate(t: np.ndarray, times: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Poses at ``t`` (linear, yaw unwrapped); NaN outside ``times``."""
    yaw = np.unwrap(poses[:, 2])
    out = np.stack([np.interp(t, times, poses[:, i]) for i in (0, 1)] + [np.interp(t, times, yaw)], 1)
    out[(t < times[0]) | (t > times[-1])] = np.nan
    return out


def _on_model(scan: np.ndarray, pose: np.ndarray, tree, gate: float) -> float:
    d, _ = tree.query(se2.from_frame(pose, scan), distance_upper_bound=gate)
    return float(np.isfinite(d).mean()) if len(d) else 0.0


def _carry(
    wrong: np.ndarray, other: np.ndarray, tied: np.ndarray, diff: np.ndarray, a: int, b: int, threshold: float
) -> np.ndarray:
    """The ties of the stretch ``a:b`` that take the verdict ``wrong`` (bool per keyframe:
    blamed on that side; ``other``: blamed on the other side): where none blames the other side,
    the ties from which every keyframe up to the nearest keyframe blamed in ``wrong`` (either
    way) differs from that keyframe's gap ``diff`` ((K, 2), m) by at most ``threshold``. A
    trajectory that jumps (a failed match, a relocalisation) changes the gap; both jumping alike
    would be a coincidence."""
    out = np.zeros(len(wrong), bool)
    if other[a:b].any() or not wrong[a:b].any():
        return out
    decided = np.flatnonzero(wrong[a:b]) + a
    for k in np.flatnonzero(tied[a:b]) + a:
        for j in (decided[decided < k][-1:], decided[decided > k][:1]):
            if len(j):
                lo, hi = sorted((int(j[0]), k))
                if (np.hypot(*(diff[lo : hi + 1] - diff[j[0]]).T) <= threshold).all():
                    out[k] = True
                    break
    return out


def _verdict(slam: int, loc: int, n: int) -> str:
    """A stretch's verdict: the side most of its keyframes blame, if they are most of it."""
    if max(slam, loc) * 2 <= n:
        return "undecided"
    return "slam" if slam > loc else "localizer"


def cross_check(
    keys: ScanSequence,
    slam_poses: np.ndarray,
    loc_times: np.ndarray,
    loc_poses: np.ndarray,
    features: list[MapFeature],
    threshold: float = 0.10,
    gate: float = 0.05,
    decisive: float = 0.05,
) -> CrossCheck:
    """``keys``: the keyframes' scans (stamps on the localizer's clock); ``slam_poses``: their
    poses in the storey frame; ``decisive``: the share of returns by which a pose must win."""
    loc = interpolate(keys.stamps, loc_times, loc_poses)
    gap = np.hypot(*(loc[:, :2] - slam_poses[:, :2]).T)
    off = np.nan_to_num(gap, nan=0.0) > threshold
    slam_wrong, loc_wrong = np.zeros(len(gap), bool), np.zeros(len(gap), bool)
    tied = np.zeros(len(gap), bool)
    tree = model_reference(features).tree if features else None
    for k in np.flatnonzero(off):
        pts = keys.points(k, 12.0)
        s, m = (_on_model(pts, p, tree, gate) for p in (slam_poses[k], loc[k])) if tree else (0.0, 0.0)
        if m > s + decisive:
            slam_wrong[k] = True
        elif s > m + decisive:
            loc_wrong[k] = True
        else:
            tied[k] = True
    runs = np.flatnonzero(np.diff(np.r_[0, off.astype(int), 0]))
    diff = loc[:, :2] - slam_poses[:, :2]
    carried = np.zeros(len(gap), bool)
    for a, b in zip(runs[::2], runs[1::2], strict=True):
        to_loc = _carry(loc_wrong, slam_wrong, tied, diff, a, b, threshold)
        to_slam = _carry(slam_wrong, loc_wrong, tied, diff, a, b, threshold)
        loc_wrong |= to_loc
        slam_wrong |= to_slam
        carried |= to_loc | to_slam
    tied &= ~carried
    intervals = [
        {
            "from_s": round(float(keys.stamps[a]), 3),
            "to_s": round(float(keys.stamps[b - 1]), 3),
            "keyframes": int(b - a),
            "max_gap_m": round(float(gap[a:b].max()), 3),
            "judged_wrong": _verdict(int(slam_wrong[a:b].sum()), int(loc_wrong[a:b].sum()), b - a),
        }
        for a, b in zip(runs[::2], runs[1::2], strict=True)
    ]
    return CrossCheck(
        threshold, int(np.isfinite(gap).sum()), gap, slam_wrong, loc_wrong, tied, intervals, carried
    )
