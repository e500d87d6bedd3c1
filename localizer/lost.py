"""Saying when the track is lost, instead of returning a wrong trajectory silently, and trying
to find it again from the semantic features (a local search scored by explicit associations)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from bimloc.core.bag import Sensor
from bimloc.localizer.associate import associate
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.extract import ScanFeatures
from bimloc.localizer.geometry import MapGeometry, prepare
from bimloc.localizer.predict import Prediction, predict
from bimloc.query.features import MapFeature

# What an Event says happened to the track.
EventKind = Literal["initial-pose", "no-associations", "residuals", "relocalised", "recovered"]
# the problems a search around the pose can solve (residuals alone do not put the pose elsewhere)
SEARCHED: tuple[EventKind, ...] = ("initial-pose", "no-associations")


@dataclass
class Event:
    stamp: float
    scan: int
    kind: EventKind
    message: str


@dataclass
class LostMonitor:
    """Watches each detection: distance without associations, exploding residuals, and whether
    the initial pose found the map at all within the first metre."""

    cfg: LocalizerConfig
    events: list[Event] = field(default_factory=list)
    lost: bool = False
    _dry: float = 0.0  # metres since the last association
    _bad: int = 0  # consecutive keyframes with large residuals
    _travelled: float = 0.0
    _matched_early: int = 0
    initial_checked: bool = False
    reason: EventKind | None = None  # the problem that made the track lost
    _unsearched: float = 0.0  # metres driven while lost since the last search

    def update(
        self, stamp: float, scan: int, moved: float, n_assoc: int, residuals: list[float]
    ) -> str | None:
        """Feed one detection; returns the kind of a new problem, or None."""
        c = self.cfg.lost
        self._travelled += moved
        self._dry = 0.0 if n_assoc else self._dry + moved
        # one displaced wall must not count: lost means most associations no longer fit
        big = bool(residuals) and float(np.mean(np.asarray(residuals) > c.residual_limit)) > 0.5
        self._bad = self._bad + 1 if big else 0
        if not self.initial_checked:
            self._matched_early += n_assoc
            if self._travelled >= c.initial_check_distance:
                self.initial_checked = True
                if self._matched_early < 3:
                    return self._report(
                        stamp,
                        scan,
                        "initial-pose",
                        f"initial pose matched {self._matched_early} map features in the first {self._travelled:.1f} m: it is probably off by more than a metre",
                    )
        if self.lost:
            if n_assoc >= 2 and not big:
                self.lost = False
                self.events.append(Event(stamp, scan, "recovered", "track recovered"))
            self._unsearched += moved
            return None
        if self._dry >= c.no_association_distance:
            return self._report(
                stamp, scan, "no-associations", f"no map feature matched for {self._dry:.1f} m"
            )
        if self._bad >= c.residual_keyframes:
            return self._report(
                stamp,
                scan,
                "residuals",
                f"residuals above {c.residual_limit} sigma for {self._bad} detections",
            )
        return None

    def search_again(self) -> bool:
        """Whether a lost track should search around its pose again: a search refuses a scene
        that fits along a whole corridor, and further on a corridor's end or a column can make
        it unique, so it is repeated every ``lost.search_again`` metres driven while lost."""
        due = self.lost and self.reason in SEARCHED and self._unsearched >= self.cfg.lost.search_again
        if due:
            self._unsearched = 0.0
        return due

    def _report(self, stamp: float, scan: int, kind: EventKind, message: str) -> EventKind:
        self.lost = True
        self.reason = kind
        self._unsearched = 0.0
        self.events.append(Event(stamp, scan, kind, message))
        return kind


def relocalise(
    features: list[MapFeature],
    scan: ScanFeatures,
    around: np.ndarray,
    sensor: Sensor,
    min_length: float,
    cfg: LocalizerConfig,
    predict_fn: Callable[[MapGeometry, np.ndarray, Sensor], Prediction] = predict,
) -> np.ndarray | None:
    """The pose near ``around`` where the scan explains the most map features, if it is clearly
    better than any pose more than a metre away from it (a symmetric corridor is refused)."""
    c = cfg.lost
    steps = np.arange(-c.search_radius, c.search_radius + 1e-9, c.search_step)
    yaws = np.arange(-c.search_yaw, c.search_yaw + 1e-9, c.search_yaw_step)
    wide = Sensor(sensor.mount, -np.pi, np.pi, sensor.range_min, sensor.range_max)
    scored: list[tuple[float, np.ndarray]] = []
    geo = prepare(features)
    # the search scores poses by how many features match: the tight gate, no room for map error
    gates = replace(cfg.associate, displaced_gate=0.0)
    for dx in steps:
        for dy in steps:
            xy = around[:2] + np.array([dx, dy])
            pred_all = predict_fn(geo, np.array([*xy, around[2]]), wide)
            for dyaw in yaws:
                pose = np.array([*xy, around[2] + dyaw])
                assocs = associate(scan, pose, pred_all, min_length, gates)
                score = sum(2.0 if a.kind != "wall" else 1.0 for a in assocs)
                if score:
                    scored.append((score, pose))
    if not scored:
        return None
    scored.sort(key=lambda s: -s[0])
    best_score, best = scored[0]
    rival = next((s for s, p in scored[1:] if np.hypot(*(p[:2] - best[:2])) > 1.0), 0.0)
    if best_score < 3 or rival >= 0.8 * best_score:
        return None
    return best
