"""How good the robot's odometry heading is, learnt from the localizer's own estimates.

The odometry noise in :class:`~bimloc.localizer.config.NoiseConfig` describes the worst wheel
odometry a user expects (a poorly calibrated robot drifting ~10 % of the distance). A robot
whose heading is far better than that is done a disservice by it: after a turn the heading
looks several degrees uncertain, so one wall segment (furniture along a wall, a traced wall a
few degrees off) may rotate the pose that the odometry had right, and the error then grows
with every metre driven on that heading.

So the heading's noise is measured where the map fixed the heading better than odometry
could: over each stretch of ``chunk`` metres (or ``chunk_angle`` radians) between two
keyframes whose marginal heading sigmas (``Keyframe.cov``) are both below ``fixed`` times the
stretch's odometry heading sigma, the heading change of their final estimates is compared
with the odometry's. The
median of those differences squared, whitened by the configured model, over the last
``window`` such stretches, says how much looser the model is than the robot (the median,
not the mean: a few stretches where a wrong association turned the estimate must not decide).
Its square root scales the configured heading sigmas, never above them (the configuration
is the ceiling) and never below ``min_factor`` of them.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from bimloc.core import se2
from bimloc.localizer.config import HeadingNoiseConfig, NoiseConfig
from bimloc.localizer.horizon import Keyframe, odometry_sigmas

_CHI2_1_MEDIAN = 0.4549  # median of a chi-square variable with one degree of freedom


@dataclass
class HeadingNoise:
    """The factor (0, 1] on the configured odometry heading sigmas, updated per final keyframe."""

    cfg: HeadingNoiseConfig
    noise: NoiseConfig
    factor: float = 1.0
    _start: Keyframe | None = None
    _prev: Keyframe | None = None
    _var: float = 0.0  # configured heading variance of the stretch so far (rad^2)
    _moved: tuple[float, float] = (0.0, 0.0)  # m driven, rad turned in the stretch so far
    _q: deque = field(default_factory=deque)  # whitened squared differences of recent stretches

    def update(self, kf: Keyframe, scale: float = 1.0) -> float:
        """Take one keyframe whose estimate is final (``scale``: the calibrated odometry
        distance scale); returns the factor."""
        if not self.cfg.enabled:
            return self.factor
        prev, self._prev = self._prev, kf
        if prev is None or self._start is None or kf.cov is None or prev.cov is None:
            self._restart(kf)
            return self.factor
        d = se2.between(prev.odom, kf.odom) * np.array([scale, scale, 1.0])
        self._var += float(odometry_sigmas(d, self.noise)[2]) ** 2
        self._moved = (self._moved[0] + float(np.hypot(d[0], d[1])), self._moved[1] + abs(float(d[2])))
        if self._moved[0] < self.cfg.chunk and self._moved[1] < self.cfg.chunk_angle:
            return self.factor
        start = self._start
        fixed = self.cfg.fixed**2 * self._var
        if start.cov is not None and start.cov[2, 2] < fixed and kf.cov[2, 2] < fixed:
            turned_est = se2.wrap(float(kf.estimate[2] - start.estimate[2]))
            turned_odo = se2.wrap(float(kf.odom[2] - start.odom[2]))
            self._q.append(se2.wrap(turned_est - turned_odo) ** 2 / self._var)
            while len(self._q) > self.cfg.window:
                self._q.popleft()
            if len(self._q) >= self.cfg.min_stretches:
                ratio = float(np.median(self._q)) / _CHI2_1_MEDIAN
                self.factor = float(np.clip(np.sqrt(ratio), self.cfg.min_factor, 1.0))
        self._restart(kf)
        return self.factor

    def restart(self) -> None:
        """Forget the stretch under way (the estimate jumped: a re-localisation)."""
        self._start = self._prev = None

    def _restart(self, kf: Keyframe) -> None:
        self._start, self._var, self._moved = kf, 0.0, (0.0, 0.0)
