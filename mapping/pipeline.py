"""Recording + BIM features + initial pose -> SLAM map in the storey frame -> comparison. The
SLAM uses the recording only; the BIM enters at the alignment, after the map is made."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bimloc.mapping.align import Alignment, align, apply_alignment
from bimloc.mapping.compare import Comparison, compare, withhold
from bimloc.mapping.config import MappingConfig
from bimloc.mapping.crosscheck import CrossCheck, cross_check
from bimloc.mapping.grid import Beams, OccupancyGrid, beams, build_grid
from bimloc.mapping.lines import line_map
from bimloc.mapping.scans import ScanSequence
from bimloc.mapping.selfcheck import SelfCheck, check_map
from bimloc.mapping.slam import SlamResult, run_slam
from bimloc.query.features import MapFeature


@dataclass
class MapComparison:
    """Everything one comparison made: the SLAM map, its alignment to the model, the aligned
    keyframe poses and beams, the occupancy grid and line map, the verdicts, and the map's
    self-check (and cross-check, when a localizer trajectory was given)."""

    slam: SlamResult
    alignment: Alignment
    poses: np.ndarray  # keyframe poses in the storey frame
    beams: Beams
    grid: OccupancyGrid
    comparison: Comparison
    lines: np.ndarray  # (S, 4) line map of the static structure, storey frame
    check: SelfCheck
    cross: CrossCheck | None = None  # against the localizer's trajectory, if one was given


def referee_surfaces(features: list[MapFeature], cmp: Comparison) -> list[MapFeature]:
    """The surfaces the cross-check's referee scores the SLAM and the localizer poses against:
    the model without the elements ``cmp`` found displaced or absent. The localizer fits the
    model by construction, so such an element would side with it exactly where the model is
    wrong; a SLAM error moves the other surfaces in view too, and with none left the referee
    ties, which distrusts the SLAM."""
    off = {e.global_id for e in cmp.elements if e.status in ("displaced", "absent")}
    return [f for f in features if f.global_id not in off]


def map_and_compare(
    seq: ScanSequence,
    features: list[MapFeature],
    initial_pose: np.ndarray,
    cfg: MappingConfig | None = None,
    localized: tuple[np.ndarray, np.ndarray] | None = None,
) -> MapComparison:
    """``localized``: the BIM localizer's trajectory (times, storey-frame poses) of the same
    recording; where it and the SLAM disagree and the SLAM is judged wrong (or the referee
    cannot tell), no verdicts: the comparison is made once without the cross-check, the
    referee scores against :func:`referee_surfaces` of it, and, where it distrusts keyframes
    the self-check trusted, the comparison is made again without their evidence."""
    cfg = cfg or MappingConfig()
    slam = run_slam(seq, cfg.slam, cfg.match, origin=np.asarray(initial_pose, float))
    keys = slam.scans
    # first pass: static returns placed by the initial pose only, fitted to the model
    b0 = beams(keys, slam.poses, cfg.grid.max_free)
    g0 = build_grid(b0, cfg.grid)
    ends = b0.endpoints[b0.hit]
    static = g0.lookup(g0.static(), ends).astype(bool)
    al = align(ends[static], features, cfg.align, b0.direction[b0.hit][static])
    poses = apply_alignment(al, slam.poses)
    b = beams(keys, poses, cfg.grid.max_free)
    g = build_grid(b, cfg.grid)
    chk = check_map(keys, poses, slam.loops, al, cfg.check, slam.loop_residuals)
    cmp, cc = compare(features, b, g, cfg.compare, chk.distrusted), None
    if localized is not None:
        cc = cross_check(keys, poses, *localized, referee_surfaces(features, cmp))
        if (cc.distrusted & ~chk.distrusted).any():
            cmp = compare(features, b, g, cfg.compare, chk.distrusted | cc.distrusted)
    if chk.weak_alignment:
        cmp = withhold(cmp, chk.weak_alignment)
    return MapComparison(slam, al, poses, b, g, cmp, line_map(g), chk, cc)
