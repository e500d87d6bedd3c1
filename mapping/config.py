"""Typed settings of the mapping layer (frozen dataclasses), loadable from a TOML file whose
tables are named like the fields of :class:`MappingConfig` (``[slam]``, ``[match]``...)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from bimloc.core import config


@dataclass(frozen=True)
class MatchConfig:
    """Scan matching (``[match]``): the ICP's shrinking gates, its robust weights and trust region,
    what makes a match good, and the correlative search used where ICP alone fails."""

    gate_start: float = 1.0  # ICP correspondence gate, shrinking geometrically to gate_end (m)
    gate_end: float = 0.1
    gate_steps: int = 4
    iterations: int = 12  # Gauss-Newton steps per gate
    huber: float = 0.3  # Huber threshold as a share of the gate
    min_inlier_ratio: float = 0.35  # a match is "good" above this share of points in the gate...
    max_rmse: float = 0.05  # ...and below this point-to-line RMS (m)
    min_sigma: float = 0.01  # floor of the per-point noise used for the edge information (m)
    correlation: float = 8.0  # discount of the point count (neighbouring beams are correlated)
    max_step: float = 0.25  # ICP trust region: one step moves at most this share of the gate...
    max_step_yaw: float = 0.05  # ...and turns at most this much (rad)
    search_res: float = 0.05  # correlative search grid (m, rad)
    search_ang_res: float = 0.0175
    search_sigma: float = 0.05
    search_points: int = 120


@dataclass(frozen=True)
class SlamConfig:
    """The pose graph (``[slam]``): when a keyframe is made, the local submap and its gates,
    odometry noise, and how loops are proposed, agreed on, weighted and removed again."""

    min_move: float = 0.15  # keyframe when odometry moved this far (m) or turned (rad)
    min_turn: float = 0.15
    max_range: float = 30.0  # returns beyond this are not matched (m)
    voxel: float = 0.05  # reference clouds thinned to one point per voxel (m)
    submap: int = 8  # local matching against at least this many previous keyframes...
    submap_length: float = 2.0  # ...covering at least this much path (m)...
    submap_max: int = 40  # ...but never more keyframes than this
    local_search: tuple[float, float] = (0.8, 0.6)  # correlative box when ICP fails (m, rad)
    # a local match may differ from odometry by at most t0 + a*distance (m) and r0 + b*|turn|
    # (rad): (t0, r0, a, b); b also widens the correlative window in turns
    local_gate: tuple[float, float, float, float] = (0.25, 0.4, 0.5, 0.5)
    local_prior: tuple[float, float] = (0.03, 0.2)  # ICP's prior at odometry: sigma = a + b*distance (m)
    degenerate_sigma: float = 0.05  # a match direction less certain than this (m) is left to odometry...
    degenerate_support: float = 25.0  # ...and so is one that fewer matched points than this face
    pin_sigma: float = 0.005  # m: how hard ICP holds a weak direction where it was told to
    pin_heading_sigmas: float = 1.0  # a pinned re-match turned more sigmas than this: no match
    odom_sigma: tuple[float, float, float] = (0.05, 0.05, 0.03)  # floor per step (m, m, rad)
    odom_rate: tuple[float, float] = (0.1, 0.1)  # sigma grows with distance (m/m) and turn (rad/rad)
    loop_radius: float = 4.0  # candidates within this distance of the current estimate (m)
    loop_gap: int = 30  # ...and at least this many keyframes back...
    loop_min_path: float = 5.0  # ...and this much path (m) back
    loop_every: int = 3  # try loop closure every n-th keyframe
    loop_search: tuple[float, float] = (1.0, 0.5)  # correlative box for loop closure (m, rad)
    loop_min_inlier_ratio: float = 0.35  # revisits from elsewhere overlap partly...
    loop_max_rmse: float = 0.04  # ...so fit quality and agreement between loops decide
    loop_min_information: float = 1e3  # smallest eigenvalue: no loop from a featureless corridor
    loop_drift: float = 0.04  # the search radius grows by this share of the path since the last loop
    loop_max_search: float = 3.0  # largest correlative box (m)
    loop_agree: tuple[float, float] = (0.25, 0.05)  # two loops agree within (m, rad) of each other
    loop_pending: int = 24  # a loop waits this many keyframes for a second one that agrees
    loop_window: int = 6  # a loop reference aggregates keyframes j-w..j+w
    loop_kernel: float = 1.0  # Cauchy kernel width on loop edges (whitened units)
    loop_sigma_scale: float = 3.0  # loop edges are trusted this much less than the ICP says
    # after optimisation a loop farther than this (m, rad) from the map is removed and the graph
    # optimised again
    loop_max_residual: tuple[float, float] = (0.10, 0.02)


@dataclass(frozen=True)
class GridConfig:
    """The occupancy grid (``[grid]``): cell size, how far free space is traced, log-odds weights,
    and when an occupied cell counts as static."""

    resolution: float = 0.05  # m
    max_free: float = 12.0  # free space is traced at most this far, also for beams with no return (m)
    l_hit: float = 0.85  # log-odds update per hit / per pass
    l_miss: float = -0.4
    dynamic_ratio: float = 0.3  # a cell occupied in fewer than this share of its observations is dynamic
    min_hits: int = 2


@dataclass(frozen=True)
class AlignConfig:
    """Fitting the SLAM map to the model (``[align]``): the robust fit's gates, and the search for
    the offset most elements agree with."""

    gates: tuple[float, ...] = (0.5, 0.25, 0.12, 0.06)  # robust fit gates, shrinking (m)
    iterations: int = 10
    min_points: int = 50
    tight: float = 0.03  # the agreement gate of the final fit (m)
    search: float = 0.4  # the final fit starts from the best offset on a grid of +-search (m)...
    search_step: float = 0.03  # ...at this step, scored by element support
    cap: int = 10  # an element with fewer returns than this at its best offset weighs less than 1
    prior: float = 1.0  # support (elements) lost per metre away from the initial pose (tie-breaker)


@dataclass(frozen=True)
class CompareConfig:
    """The verdicts per element (``[compare]``): what counts as evidence for a face, the tolerances
    of "displaced", what "absent" needs, the local reference a face is judged against, and when
    too little or distrusted evidence gives no verdict."""

    step: float = 0.05  # face sampling step (m)
    band: float = 0.6  # hits within this distance across a face can be evidence for it (m)
    end_trim: float = 0.15  # face ends are shared with neighbours: not evidence (m)
    tolerance: float = 0.05  # |offset| above this at either face end -> displaced (m)
    angle_tolerance: float = 0.035  # rad
    min_coverage: float = 0.25  # share of a face's samples with evidence before any verdict
    min_agree: float = 0.5  # share of hit samples that must agree with the fitted offset
    agree: float = 0.04  # m
    pass_ratio: float = 0.6  # share of observed samples crossed by beams -> absent
    min_passes: int = 2  # beams through a bin, returning from beyond it, before it counts as crossed
    max_incidence: float = 1.31  # beams farther than this from a surface's normal graze it (rad, 75 deg)
    min_baseline: float = 1.0  # "absent" needs beams through it cast from points this far apart (m)
    explained: float = 0.1  # a return this close to another element's surface is that element's (m)
    # a return's error along a surface's normal: the scanner's range noise (range_sigma +
    # range_sigma_per_m * range, m) times the beam's cosine to the normal, and the map's heading
    # error (heading_sigma, rad) times the return's lever along the surface (range * sine); a
    # return from beyond the grid's max_free counts where that is no more than a return within
    # max_free can have (grazing at max_free)
    range_sigma: float = 0.015
    range_sigma_per_m: float = 0.001
    heading_sigma: float = 0.0035
    local_radius: float = 6.0  # the map's local offset is taken from confirmed faces this close (m)
    local_min_hits: int = 5  # ...with at least this many hit bins...
    local_min_elements: int = 3  # ...of at least this many other elements agreeing...
    local_min_share: float = 0.5  # ...and at least this share of the elements seen there
    reference_cos: float = 0.87  # a face is checked against neighbours facing within 30 deg of it...
    reference_elements: int = 2  # ...at least this many of them agreeing (or all, if fewer)
    co_min_returns: int = 20  # a neighbour is a reference where the element's keyframes saw it this often
    bend_step: float = 0.5  # a face is checked for straightness in stretches this long (m)...
    bend_min_returns: int = 10  # ...each with this many returns...
    max_bend: float = 0.01  # ...none farther than this off its fitted line (m)
    min_displaced_seen: float = 0.5  # a displaced face needs this much of it seen at its offset (m)
    min_angle_span: float = 1.0  # a face's angle is judged over at least this much seen length (m)
    element_agree: float = 0.06  # an element's seen faces fit one offset within this (m)
    visit_gap: int = 20  # keyframes without seeing a surface that end one visit of it
    visit_min_hits: int = 20  # returns a visit needs before its offset counts
    pass_agree: float = 0.05  # two visits placing a surface this far apart: the map disagrees (m)
    pass_window: float = 0.3  # returns this close to the fitted surface count for a visit's place (m)
    max_distrust: float = 0.5  # most evidence from distrusted keyframes -> no verdict
    unmodelled_distance: float = 0.2  # static cells farther than this from the model (m)
    unmodelled_min_cells: int = 6


@dataclass(frozen=True)
class CheckConfig:
    """The map's self-check (``[check]``): how weak an alignment may be, and how keyframes of
    different passes over one place are checked against each other."""

    min_inlier_ratio: float = 0.3  # alignment weaker than this: no verdicts, --apply refuses
    min_margin: float = 0.5  # support of the chosen alignment over the best one >10 cm away (elements)
    every: int = 4  # check every n-th keyframe against the other passes (and every loop edge)
    gap: int = 30  # keyframes at least this far apart in the sequence are another pass
    radius: float = 2.0  # ...and within this distance (m)
    min_frames: int = 3  # keyframes of other passes needed for a check
    max_frames: int = 12
    max_range: float = 12.0  # returns used (m)
    voxel: float = 0.05  # m
    min_overlap: float = 0.5  # share of the scan on the other passes' map, else not checkable
    lever: float = 3.0  # a rotation counts as the motion of a point this far away (m)
    min_information: float = 0.01  # directions constrained less than this share of the best: ignored
    max_residual: float = 0.05  # a correction beyond this: the map disagrees with itself here (m)
    loop_window: int = 8  # keyframes either side of a loop end distrusted for its residual


@dataclass(frozen=True)
class MappingConfig:
    """Everything the mapping layer is tuned by, one table per stage."""

    match: MatchConfig = field(default_factory=MatchConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    grid: GridConfig = field(default_factory=GridConfig)
    align: AlignConfig = field(default_factory=AlignConfig)
    compare: CompareConfig = field(default_factory=CompareConfig)
    check: CheckConfig = field(default_factory=CheckConfig)


def load_config(path: str | Path | None = None) -> MappingConfig:
    """The defaults, overridden by ``[mapping]`` of ``bimloc.toml`` and by the file at ``path``
    (tables named like the fields: ``[slam]``, ``[match]``...); see :mod:`bimloc.core.config`."""
    return config.load(MappingConfig, "mapping", path)
