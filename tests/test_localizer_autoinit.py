"""``--initial-pose auto`` verified by tracking: the candidates' tracks decide, a near tie between
places apart is refused naming both, a start the localizer lost is never the answer."""

from __future__ import annotations

import numpy as np
from test_localizer_synth import BEAMS

from bimloc.core.bag import Scan
from bimloc.localizer.autoinit import Track, choose, drive_window
from bimloc.localizer.config import LocalizerConfig

CFG = LocalizerConfig()


def _track(x: float, fit: float, lost: bool = False, end_dx: float = 10.0) -> Track:
    start = np.array([x, 1.0, 0.0])
    end = start + np.array([end_dx, 0.0, 0.0])
    return Track(start, end, fit, lost, np.stack([start, end]))


def test_the_best_track_wins_where_rivals_fit_clearly_worse() -> None:
    best, why = choose([_track(2.0, 0.6), _track(20.0, 0.83), _track(40.0, 0.7)], CFG)
    assert best is not None and best.start[0] == 20.0, why
    assert "found x=20.00" in why


def test_two_places_that_track_alike_are_refused_naming_both() -> None:
    best, why = choose([_track(2.0, 0.82), _track(20.0, 0.80)], CFG)
    assert best is None
    assert "x=2.00" in why and "x=20.00" in why and "--initial-pose" in why


def test_tracks_that_end_together_are_one_place_and_lost_tracks_never_win() -> None:
    # two starts 1.5 m apart whose tracks converged are the same answer, not rivals
    best, _ = choose([_track(2.0, 0.82), _track(3.5, 0.81, end_dx=8.5)], CFG)
    assert best is not None and best.start[0] == 2.0
    best, why = choose([_track(2.0, 0.9, lost=True), _track(20.0, 0.5, lost=True)], CFG)
    assert best is None and "lost" in why
    best, why = choose([_track(2.0, 0.2)], CFG)  # fits the map nowhere
    assert best is None and "not here" in why


def test_the_window_is_the_first_metres_driven() -> None:
    scans = [Scan(i, 0.1 * i, np.ones(len(BEAMS)), BEAMS, np.array([0.25 * i, 0.0, 0.0])) for i in range(100)]
    assert len(drive_window(scans, 10.0)) == 41  # 0 .. 10 m at 0.25 m a scan
