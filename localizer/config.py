"""The localizer's settings: one frozen dataclass per stage, loadable from TOML.

Defaults follow the paper where it gives a number (6 m query radius, N = 3 objects in the
horizon) and the Hokuyo UTM-30LX datasheet for the sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from bimloc.core import config
from bimloc.core.errors import BimlocError


@dataclass(frozen=True, slots=True)
class ExtractConfig:
    """Split-and-merge line extraction (Pfister et al. weighted line fitting)."""

    range_sigma: float = 0.015  # per-beam range noise (m), UTM-30LX: +-30 mm at 3 sigma-ish
    bearing_sigma: float = 0.0005  # per-beam angular jitter (rad)
    break_distance: float = 0.15  # a gap this large (plus the beam spacing) starts a new cluster
    split_distance: float = 0.06  # split a segment where a point is this far from its chord
    merge_angle: float = 0.15  # try merging neighbours whose lines differ by less (rad)
    min_points: int = 8  # fewer points than this do not make a segment
    max_gap: float = 0.35  # a segment may not span an along-line gap larger than this (m)
    min_column_side: float = 0.12  # shortest visible column face (m)
    corner_gap: float = 0.12  # endpoints of an L-shape's two legs may be at most this far apart
    corner_min_angle: float = 1.2  # the two legs of an L-shape meet at least this steeply (rad)


@dataclass(frozen=True, slots=True)
class AssociateConfig:
    """Gates of the map -> sensor association; ambiguous matches are refused."""

    angle_gate: float = 0.12  # |measured - predicted wall normal angle| (rad) at most ...
    # ... and at most this many sigmas of the angle's innovation (the pose's heading sigma, the
    # segment's fit and the map's angle sigma): a heading the odometry knows to a degree is not
    # turned 6 degrees by a segment that only the fixed gate would let through
    angle_gate_sigmas: float = 3.0
    distance_gate: float = 0.25  # |measured - predicted wall distance| (m): the scale of the match cost
    # m: a segment this far from a face (at its estimated offset) may still be that face standing
    # elsewhere as built, if no other face explains it (the ambiguity test decides)
    displaced_gate: float = 0.6
    overlap_tolerance: float = 0.3  # a segment may stick out of the visible wall part by this (m)
    min_overlap: float = 0.7  # fraction of the measured segment lying on the map wall
    point_gate: float = 0.3  # corner / column vertex distance gate (m)
    ambiguity_ratio: float = 2.0  # second-best cost must exceed best * ratio, or refuse
    same_line_distance: float = 0.05  # two map faces closer than this on one line are one line
    # a wall association's angle variance carries its face's turn: each end within the map's
    # distance sigma (``noise.wall_map_distance``), so a short face fixes the heading less than a
    # long wall (see ``associate``). Off by default: it helps where faces are traced or built
    # with end errors and costs a little where the model is exact (README, localizer section)
    face_turn: bool = False


@dataclass(frozen=True, slots=True)
class NoiseConfig:
    """Factor noise. Map sigmas add to the fit's own covariance: the BIM is not the building."""

    wall_map_distance: float = 0.01  # m
    wall_map_angle: float = 0.005  # rad
    point_range: float = 0.02  # m (corner / column vertex)
    point_bearing: float = 0.01  # rad
    map_point: float = 0.02  # prior sigma of a map point variable (m)
    map_point_kernel: str = "huber"  # "gaussian" | "huber" | "cauchy": the map point prior's tail
    # a wall face's offset prior: core sigma = the model's as-built tolerance (m); beyond k sigmas
    # a robust tail, so a wall may stand 0.1-0.5 m elsewhere at a bounded cost
    wall_offset: float = 0.02
    wall_offset_k: float = 1.0
    wall_offset_kernel: str = "cauchy"  # "huber" (constant pull beyond k) | "cauchy" (fading pull)
    offset_flag: float = 0.05  # an estimated wall offset beyond this does not fit the model (m)
    odom_translation: float = 0.05  # sigma along the motion per metre travelled (m/m)
    odom_lateral: float = 0.01  # sigma across the motion per metre travelled (m/m): no side slip
    odom_rotation: float = 0.05  # sigma per metre travelled (rad/m)
    odom_rotation_per_rad: float = 0.05  # sigma per radian turned (rad/rad)
    odom_floor: float = 0.002  # minimum odometry sigma (m and rad)
    huber_k: float = 1.5  # robust kernel threshold (whitened units)
    inlier_chi: float = 3.0  # a measurement whose whitened residual exceeds this is an outlier

    def __post_init__(self) -> None:
        if self.wall_offset_kernel not in ("cauchy", "huber"):
            raise BimlocError(
                f"noise.wall_offset_kernel must be cauchy or huber, not {self.wall_offset_kernel!r}"
            )
        if self.map_point_kernel not in ("gaussian", "huber", "cauchy"):
            raise BimlocError(
                f"noise.map_point_kernel must be gaussian, huber or cauchy, not {self.map_point_kernel!r}"
            )


@dataclass(frozen=True, slots=True)
class HorizonConfig:
    """Moving horizon of keyframe poses (paper: truncated to the last N map objects)."""

    objects: int = 3  # N: distinct map objects kept in the horizon
    min_poses: int = 3  # never fewer keyframes than this
    max_poses: int = 12  # never more, whatever N says
    drop_batch: int = 3  # drop at least this many keyframes at once (each drop marginalises)
    # wall faces' normal-offset variables: "all" (every face from its first sight), "misfit"
    # (only faces that misfitted offset_after times), "off" (the model is the building)
    wall_offsets: str = "all"
    face_memory: float = 10.0  # m: a face out of sight keeps its offset variable this long
    offset_after: int = 2  # misfits (residual > inlier_chi) before a face gets its offset variable
    iterations: int = 6  # Levenberg-Marquardt iterations per optimisation
    initial_sigma_xy: float = 0.2  # m: trust in the initial pose (gates allow ~0.25 m)
    initial_sigma_yaw: float = 0.05  # rad
    covariance: bool = True  # each keyframe's marginal covariance (GTSAM Marginals)
    degenerate_sigma: float = 0.05  # m: a pose whose largest position sigma exceeds this is degenerate
    # report the covariance as if the one wall element the position rests on most stood elsewhere
    # (where a single element fixes a direction, pose and wall cannot be told apart)
    redundancy: bool = True
    redundancy_cap: float = 0.6  # m: largest sigma that removal can give (the map-error gate)
    redundancy_forget: float = 0.002  # m: an element whose removal adds less is no longer carried
    redundancy_elements: int = 24  # elements carried at most (beyond, those out of recent view go)

    def __post_init__(self) -> None:
        if self.wall_offsets not in ("misfit", "all", "off"):
            raise BimlocError(f"horizon.wall_offsets must be misfit, all or off, not {self.wall_offsets!r}")


@dataclass(frozen=True, slots=True)
class LostConfig:
    """When to say that the track is lost instead of returning a wrong trajectory."""

    no_association_distance: float = 4.0  # m driven without any association
    residual_limit: float = 4.0  # most associations of a keyframe beyond this (sigma) ...
    residual_keyframes: int = 10  # ... over this many keyframes in a row
    initial_check_distance: float = 1.0  # m driven before the initial pose is judged
    relocalize: bool = True  # search around the pose from semantic features when lost
    search_radius: float = 2.0  # m
    search_step: float = 0.25  # m
    search_yaw_step: float = 0.1  # rad, over +-search_yaw
    search_yaw: float = 0.5  # rad
    search_again: float = 1.0  # m driven while lost between searches


@dataclass(frozen=True, slots=True)
class GlobalConfig:
    """``--initial-pose auto``: the global search for the first pose (bimloc.localizer.globalloc)."""

    resolution: float = 0.2  # m: likelihood field cells (and the search's position step)
    sigma: float = 0.2  # m: spread of the likelihood around a face (covers the rounding)
    max_range: float = 15.0  # m: beams beyond are not matched (the heading step shrinks with it)
    max_points: int = 300  # scan points matched, thinned evenly
    through_fraction: float = 0.6  # a point this far along each beam longer than 1 m ...
    through_weight: float = 1.0  # ... costs this much likelihood: beams do not pass walls
    min_points: int = 30  # fewer usable points: refuse
    clearance: float = 0.25  # m: positions at least this far from any face are searched
    levels: int = 5  # branch and bound: the coarsest block is 2^levels cells wide
    max_yaw_step: float = 0.02  # rad: heading step at most this (else resolution / range)
    search_points: int = 80  # points the branch and bound scores (thinned evenly) ...
    rescore: int = 500  # ... its best leaves are then scored on all points
    greedy_starts: int = 16  # greedy descents that seed the pruning threshold
    max_nodes: int = 200_000  # nodes kept per level at most (the best ones)
    margin: float = 0.93  # a pose scoring this fraction of the best is a rival ...
    separation: float = 1.0  # m ... if it lies this far from the best
    separation_yaw: float = 0.5  # rad ... or is turned this much
    min_score: float = 0.35  # mean likelihood per point below this: the map is not here
    # verification: the search's best and every other place scoring candidate_margin of it
    # (at most `candidates`) are each tracked by the localizer over verify_distance metres of
    # the drive; the best track must fit the map at least min_score per point and beat every
    # track starting `separation` away by verify_margin, or the search refuses
    candidate_margin: float = 0.7
    candidates: int = 6
    verify_distance: float = 10.0  # m of odometry
    verify_stride: int = 10  # every n-th scan of the track is scored
    verify_margin: float = 0.9
    window_distance: float = 3.0  # m of odometry: the first scans matched together ...
    window_angle: float = 1.5  # rad ...
    window_scans: int = 240  # ... at most
    window_stride: int = 12  # every n-th of them


@dataclass(frozen=True, slots=True)
class OdometryScaleConfig:
    """Online calibration of the wheels' distance scale from the localizer's own estimates."""

    enabled: bool = True
    chunk: float = 1.0  # m of odometry per comparison
    memory: float = 30.0  # m: older comparisons fade with this distance
    min_distance: float = 3.0  # m compared before the scale is used
    max_error: float = 0.15  # the wheels read within 1 +- this times the distance travelled


@dataclass(frozen=True, slots=True)
class HeadingNoiseConfig:
    """The odometry heading's noise learnt online (bimloc.localizer.headingnoise): the
    configured ``noise.odom_rotation*`` are the ceiling, a better robot's heading is trusted more."""

    enabled: bool = True
    chunk: float = 1.0  # m driven per compared stretch ...
    chunk_angle: float = 0.5  # rad ... or turned
    fixed: float = 0.5  # a stretch counts if the map fixed both ends' heading this much better than odometry
    window: int = 60  # the most recent stretches compared
    min_stretches: int = 10  # stretches compared before the factor is used
    min_factor: float = 0.2  # the heading sigmas shrink at most to this fraction of the configured ones


@dataclass(frozen=True, slots=True)
class LocalizerConfig:
    """Everything the localizer is tuned by (``[localizer]`` of ``bimloc.toml``, sub-tables per
    stage): when it detects, how far it asks the map, and each stage's own config."""

    # m: the paper's 6 m loses the far end of a corridor, often the one wall that fixes the
    # position along it; the UTM-30LX reaches 30 m (set 6.0 to reproduce the paper)
    query_radius: float = 30.0
    # m: reuse the last map answer (asked with radius + this) until moved this far; it only
    # trades how often the map is asked against how big the answer is (predictions are the same)
    requery_distance: float = 2.0
    trigger_distance: float = 0.15  # m driven between detections
    trigger_angle: float = 0.1  # rad turned between detections
    max_range: float = 0.0  # m; 0 takes the scan's own range_max
    extract: ExtractConfig = field(default_factory=ExtractConfig)
    associate: AssociateConfig = field(default_factory=AssociateConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    horizon: HorizonConfig = field(default_factory=HorizonConfig)
    lost: LostConfig = field(default_factory=LostConfig)
    odometry_scale: OdometryScaleConfig = field(default_factory=OdometryScaleConfig)
    heading_noise: HeadingNoiseConfig = field(default_factory=HeadingNoiseConfig)
    global_search: GlobalConfig = field(default_factory=GlobalConfig)


def load_config(path: str | Path | None = None) -> LocalizerConfig:
    """The defaults, overridden by ``[localizer]`` of ``bimloc.toml`` and by the file at
    ``path`` (its tables mirror the dataclasses); see :mod:`bimloc.core.config`."""
    return config.load(LocalizerConfig, "localizer", path)
