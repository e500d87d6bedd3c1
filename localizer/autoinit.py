"""``--initial-pose auto``: the global search's candidates, verified by tracking each of them.

The search (:mod:`bimloc.localizer.globalloc`) matches the first metres of the drive against the
map. In a building of repeated bays several places fit those metres nearly alike, and the best
of them may be wrong while the true one scores a little lower (clutter and people hide the
differences the first scans could show). A confident wrong start is worse than none, so every
candidate (the best and each other place scoring ``candidate_margin`` of it) is tracked by the
localizer itself over ``verify_distance`` metres of the drive, and each track is scored by how
well its scans fit the map at the tracked poses (the search's likelihood with its through-beam
penalty). A wrong start soon sees walls where the map has none, or loses its associations; the
true one keeps fitting. The answer is the best track's start, if that track fits the map, was
never lost, and beats every track ending ``separation`` away by ``verify_margin``. The true
place may not be among the candidates at all (the first metres fit it worse than 0.7 of a bay
elsewhere), so the track is then checked against a second, independent search: the last
``window_distance`` metres of the verified stretch, searched over the whole storey again, must
have the tracked pose among the places they fit. Otherwise one line says why, and the user
gives ``--initial-pose X Y YAW``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from bimloc.core import se2
from bimloc.core.bag import BagReplay, Scan, Sensor
from bimloc.core.errors import BimlocError
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.globalloc import Field, first_points, first_scans, fit_score, likelihood_field, search
from bimloc.localizer.pipeline import Localizer
from bimloc.query.features import MapFeature

LOST = ("initial-pose", "no-associations")  # events that say the track is not the map's


@dataclass(frozen=True)
class Track:
    """One candidate start followed by the localizer over the verification window: a wrong
    place usually stops fitting, or gets lost, once the drive leaves the stretch that fooled
    the search. Poses are (x, y in m, yaw in rad) of the base in the storey frame."""

    start: np.ndarray  # the candidate's pose of the first scan (storey frame)
    end: np.ndarray  # where the localizer had it at the end of the window
    fit: float  # mean fit per point of the scored scans at the tracked poses
    lost: bool  # the localizer reported a lost track on the way
    poses: np.ndarray  # (n, 3) the tracked pose of every scan


def drive_window(scans: Iterable[Scan], distance: float) -> list[Scan]:
    """The scans of the first ``distance`` metres of odometry (path length)."""
    out: list[Scan] = []
    travelled = 0.0
    for s in scans:
        if out:
            travelled += float(np.hypot(*se2.between(out[-1].odom, s.odom)[:2]))
            if travelled > distance:
                break
        out.append(s)
    return out


def track(
    scans: list[Scan],
    start: np.ndarray,
    source: Callable[[float, float, float], list[MapFeature]],
    sensor: Sensor,
    min_face: float,
    cfg: LocalizerConfig,
    field: Field,
) -> Track:
    """The localizer from ``start`` over ``scans``; every ``verify_stride``-th scan scored."""
    g = cfg.global_search
    loc = Localizer(source, sensor, np.asarray(start, float), min_face, cfg)
    fits, poses = [], []
    for i, s in enumerate(scans):
        poses.append(loc.step(s))
        if i % g.verify_stride == 0:
            fits.append(fit_score(field, first_points([s], sensor, g), poses[-1], g.through_weight))
    lost = any(e.kind in LOST for e in loc.lost.events)
    tracked = np.array(poses).reshape(-1, 3)
    end = tracked[-1] if len(tracked) else np.asarray(start, float)
    return Track(np.asarray(start, float), end, float(np.mean(fits)) if fits else 0.0, lost, tracked)


def confirm(scans: list[Scan], t: Track, sensor: Sensor, cfg: LocalizerConfig, field: Field) -> str | None:
    """None if the stretch's last ``window_distance`` metres, searched over the whole storey,
    fit the tracked pose among their places; else why not."""
    g = cfg.global_search
    travelled, i = 0.0, len(scans) - 1
    while i > 0 and travelled < g.window_distance:
        travelled += float(np.hypot(*se2.between(scans[i - 1].odom, scans[i].odom)[:2]))
        i -= 1
    if i == 0:
        return None  # the stretch is the first window itself: nothing independent to search
    r = search(field, first_points(first_scans(scans[i:], g), sensor, g), g)
    at = t.poses[i]
    near = [
        c
        for c in r.candidates
        if np.hypot(*(c[:2] - at[:2])) <= g.separation and abs(se2.wrap(c[2] - at[2])) <= g.separation_yaw
    ]
    if near:
        return None
    if not r.candidates:
        return f"the track from {_at(t.start)} could not be confirmed: its last metres {r.reason}"
    return (
        f"the first metres fit {_at(t.start)}, but the drive's metres {g.verify_distance - travelled:.0f}-"
        f"{g.verify_distance:g} fit {_at(r.candidates[0])}, not where that track had them ({_at(at)})"
    )


def _at(p: np.ndarray) -> str:
    return f"x={p[0]:.2f} y={p[1]:.2f} yaw={p[2]:.2f}"


def choose(tracks: list[Track], cfg: LocalizerConfig) -> tuple[Track | None, str]:
    """The verified track, or None and why (see the module docstring)."""
    g = cfg.global_search
    kept = [t for t in tracks if not t.lost]
    if not kept:
        return None, f"the localizer lost the track from each of the {len(tracks)} places the first scans fit"
    best = max(kept, key=lambda t: t.fit)
    rivals = [t for t in tracks if np.hypot(*(t.end[:2] - best.end[:2])) > g.separation]
    rival = max(rivals, key=lambda t: t.fit) if rivals else None
    if best.fit < g.min_score:
        return None, (
            f"tracked from the best start ({_at(best.start)}) the scans fit the map {best.fit:.2f} per "
            f"point (< {g.min_score}): the map is not here"
        )
    if rival is not None and not rival.lost and rival.fit >= g.verify_margin * best.fit:
        return None, (
            f"tracked over {g.verify_distance:g} m the drive fits two places alike ({_at(best.start)} "
            f"fits {best.fit:.3f}, {_at(rival.start)} fits {rival.fit:.3f}): the storey is symmetric "
            "here; give --initial-pose X Y YAW"
        )
    return best, (
        f"found {_at(best.start)} (tracked {g.verify_distance:g} m from {len(tracks)} candidates: fit "
        f"{best.fit:.3f}, best rival {rival.fit if rival is not None else 0.0:.3f})"
    )


def find_initial_pose(
    scans: list[Scan],
    features: list[MapFeature],
    source: Callable[[float, float, float], list[MapFeature]],
    sensor: Sensor,
    min_face: float,
    cfg: LocalizerConfig,
) -> tuple[np.ndarray | None, str]:
    """The first scan's pose (storey frame) from the map, or None; and a line saying why."""
    g = cfg.global_search
    field = likelihood_field([f for f in features if f.perceivable], g)
    r = search(field, first_points(first_scans(scans, g), sensor, g), g)
    if not r.candidates:
        return None, r.reason
    best, why = choose([track(scans, c, source, sensor, min_face, cfg, field) for c in r.candidates], cfg)
    if best is None:
        return None, why
    doubt = confirm(scans, best, sensor, cfg, field)
    return (None, doubt) if doubt else (best.start, why)


def auto_initial_pose(
    bag: BagReplay,
    features: list[MapFeature],
    source: Callable[[float, float, float], list[MapFeature]],
    min_face: float,
    cfg: LocalizerConfig,
) -> tuple[np.ndarray, str]:
    """``--initial-pose auto`` for a bag: the pose and a line saying what was found;
    ``BimlocError`` naming why if refused."""
    import time

    c0 = time.process_time()
    scans = drive_window(bag.scans(), cfg.global_search.verify_distance)
    pose, why = find_initial_pose(scans, features, source, bag.sensor, min_face, cfg)
    if pose is None:
        raise BimlocError(f"--initial-pose auto: {why}", bag.path)
    return pose, f"initial pose {why} in {time.process_time() - c0:.1f} s CPU"
