"""The SLAM map checks itself before it judges the building. Two questions:

- Is the alignment to the BIM strong? A low inlier ratio (few returns on modelled surfaces) or a
  small margin (another offset >10 cm away fits almost as many elements) means any offset or
  absence found may be the alignment's. Then no element gets a verdict, and ``--apply`` refuses.
- Is the map consistent where it is judged? Where the robot came back (a loop, or a second pass
  down a corridor), a keyframe's scan is matched again against the map made by the *other*
  passes, with the final poses. A consistent map needs no correction; a correction larger than
  ``max_residual`` marks the keyframe (and its neighbours) distrusted, and evidence from
  distrusted keyframes cannot make a wall absent or displaced. The correction is counted only
  along directions the match constrains, so a featureless corridor is not called inconsistent
  because a match could slide along it.
- Do the loop closures agree with the optimised map? The SLAM reports each loop edge's residual
  after optimisation (and removed those over its own limit). Around both ends of a loop whose
  residual exceeds ``max_residual`` the map is not trusted either: the two visits disagree there.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bimloc.core import se2
from bimloc.mapping.align import Alignment
from bimloc.mapping.config import CheckConfig, MatchConfig
from bimloc.mapping.scanmatch import Reference, icp, voxel_filter
from bimloc.mapping.scans import ScanSequence
from bimloc.mapping.slam import LoopResidual


@dataclass(frozen=True)
class SelfCheck:
    weak_alignment: str  # "" if strong, else why not
    residual: np.ndarray  # (K,) per keyframe: correction against the other passes (m); NaN: not checked
    distrusted: np.ndarray  # (K,) bool
    loops: list[dict] = field(default_factory=list)  # per loop edge: keyframes and residual at it
    reasons: list[str] = field(default_factory=list)  # why keyframes are distrusted, one line each


def alignment_weakness(al: Alignment, cfg: CheckConfig) -> str:
    """Why the alignment is too weak to judge walls by, or "" if it is not."""
    if not al.ok:
        return "the alignment found too few returns agreeing with the model"
    if al.inlier_ratio < cfg.min_inlier_ratio:
        return f"alignment inlier ratio {al.inlier_ratio:.3f} is below {cfg.min_inlier_ratio}"
    if al.margin < cfg.min_margin:
        return (
            f"alignment margin {al.margin:.1f} is below {cfg.min_margin} (another offset fits almost as well)"
        )
    return ""


def _residual(
    k: int, others: np.ndarray, clouds: list[np.ndarray], poses: np.ndarray, cfg: CheckConfig
) -> float:
    """Correction of keyframe k against the clouds of ``others``, in k's own frame, counted along
    the directions the match constrains (m at ``cfg.lever`` from the robot)."""
    T = se2.inverse(poses[k])
    ref = np.concatenate([se2.from_frame(se2.compose(T, poses[j]), clouds[j]) for j in others])
    if len(ref) < 30 or len(clouds[k]) < 30:
        return np.nan
    m = icp(
        clouds[k],
        Reference.build(ref, voxel=cfg.voxel),
        np.zeros(3),
        MatchConfig(gate_start=0.3, gate_end=0.1),
    )
    if m.inlier_ratio < cfg.min_overlap or not np.isfinite(m.rmse):
        return np.nan
    scale = np.array([1.0, 1.0, cfg.lever])  # a rotation moves points at the lever arm this far
    info = m.information / np.outer(scale, scale)
    w, v = np.linalg.eigh(0.5 * (info + info.T))
    c = (v.T @ (m.pose * scale))[w > cfg.min_information * w.max()]
    return float(np.hypot.reduce(c)) if len(c) else np.nan


def check_map(
    keys: ScanSequence,
    poses: np.ndarray,
    loops: list[tuple[int, int]],
    al: Alignment,
    cfg: CheckConfig,
    loop_residuals: list[LoopResidual] | tuple = (),
) -> SelfCheck:
    """``keys``: the keyframes' scans; ``poses``: their final poses (any one frame);
    ``loop_residuals``: the SLAM's loop edges with their residuals after optimisation."""
    K = len(poses)
    residual = np.full(K, np.nan)
    clouds = [voxel_filter(keys.points(k, cfg.max_range), cfg.voxel) for k in range(K)]
    todo = sorted(set(range(0, K, cfg.every)) | {k for _, k in loops})
    for k in todo:
        d = np.hypot(*(poses[:, :2] - poses[k, :2]).T)
        others = np.flatnonzero((np.abs(np.arange(K) - k) > cfg.gap) & (d < cfg.radius))
        if len(others) < cfg.min_frames:
            continue
        others = others[np.argsort(d[others])[: cfg.max_frames]]
        residual[k] = _residual(k, others, clouds, poses, cfg)
    bad = np.nan_to_num(residual, nan=0.0) > cfg.max_residual
    # keyframes within ``every`` of a bad one ("same" would return the kernel's length when K is shorter)
    distrusted = np.convolve(bad, np.ones(2 * cfg.every + 1))[cfg.every : cfg.every + K] > 0
    reasons = (
        [f"{int(bad.sum())} keyframes re-matched against other passes moved > {cfg.max_residual} m"]
        if bad.any()
        else []
    )
    loop_bad, why = loop_distrust(K, loop_residuals, cfg, residual)
    out = [
        {
            "from": int(j),
            "to": int(k),
            "residual_m": None if np.isnan(residual[k]) else round(float(residual[k]), 4),
        }
        for j, k in loops
    ]
    out += [{**r.as_dict(), "source": "optimised graph"} for r in loop_residuals]
    return SelfCheck(alignment_weakness(al, cfg), residual, distrusted | loop_bad, out, reasons + why)


def loop_distrust(
    count: int,
    loops: list[LoopResidual] | tuple,
    cfg: CheckConfig,
    residual: np.ndarray | None = None,
) -> tuple[np.ndarray, list[str]]:
    """Keyframes within ``loop_window`` of either end of a loop edge whose residual after
    optimisation is over ``max_residual`` (rotation counted at ``lever``), and why. A loop the
    SLAM removed does not shape the map; if the keyframes near one of its ends were re-matched
    against the other passes (``residual``) and all agree with them, the map is consistent
    there and the removed loop was the wrong one: that end stays trusted."""
    bad = np.zeros(count, bool)
    res = np.full(count, np.nan) if residual is None else residual
    why = []
    for r in loops:
        size = r.translation + cfg.lever * r.rotation
        if size <= cfg.max_residual:
            continue
        w = cfg.loop_window
        ends = []
        for c in (r.j, r.k):
            near = res[max(0, c - w) : min(count, c + w + 1)]
            checked = near[np.isfinite(near)]
            if not r.accepted and len(checked) and (checked <= cfg.max_residual).all():
                continue
            bad[max(0, c - w) : min(count, c + w + 1)] = True
            ends.append(f"{c}+-{w}")
        state = "kept" if r.accepted else "removed from the graph"
        kept = " and ".join(ends) if ends else "none (the other passes agree with the map at both ends)"
        why.append(
            f"loop {r.j}->{r.k} disagrees with the optimised map by {r.translation:.3f} m, "
            f"{np.degrees(r.rotation):.2f} deg ({state}): keyframes distrusted: {kept}"
        )
    return bad, why
