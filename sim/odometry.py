"""Wheel odometry that drifts like a real one: each true step, seen in the robot frame, is scaled
(``scale_error``), its rotation scaled and biased (``yaw_scale_error``, ``heading_bias`` per
metre, ``yaw_rate_bias`` per second) and perturbed by a random walk growing with distance.
On the spot the wheels slip: a turn's rotation gets its own noise (``sigma_yaw_turn``) and the
odometry reports a small translation where there was none (``turn_slip``, along one direction of
the body fixed per run: the true centre of rotation is not midway between the wheels).
The odometry frame starts at the origin (``odom`` = where the robot was switched on)."""

from __future__ import annotations

import numpy as np

from bimloc.sim.config import OdometryConfig


def _rot(th: np.ndarray, v: np.ndarray) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]])


def increments(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame steps ``(n-1, 2)`` and heading changes ``(n-1,)`` between consecutive poses."""
    dp = np.diff(poses[:, :2], axis=0)
    return _rot(-poses[:-1, 2], dp), np.angle(np.exp(1j * np.diff(poses[:, 2])))


def integrate(steps: np.ndarray, dyaw: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """Compose body-frame steps into poses ``(n, 3)`` from ``start`` (default the origin)."""
    x0 = np.zeros(3) if start is None else np.asarray(start, float)
    yaw = x0[2] + np.concatenate([[0.0], np.cumsum(dyaw)])
    xy = x0[:2] + np.vstack([np.zeros(2), np.cumsum(_rot(yaw[:-1], steps), axis=0)])
    return np.column_stack([xy, yaw])


def simulate_odometry(
    times: np.ndarray, truth: np.ndarray, cfg: OdometryConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Odometry poses ``(n, 3)`` (yaw unwrapped) and the measured twist ``(n, 2)`` (v, omega).

    With ``cfg.drift > 0`` the scale error and heading bias are scaled by one common factor
    (at most ``MAX_FACTOR``) so the odometry strays at most ``drift`` times the whole distance
    from the truth (the noise, the rotation scale and the slip stay as configured)."""
    steps, dyaw = increments(truth)
    ds = np.hypot(steps[:, 0], steps[:, 1])
    dt = np.diff(times)
    noise_xy = rng.normal(0.0, 1.0, steps.shape) * (cfg.sigma_xy * np.sqrt(ds))[:, None]
    noise_yaw = rng.normal(0.0, 1.0, ds.shape) * cfg.sigma_yaw * np.sqrt(ds)
    other_xy = np.zeros_like(steps)
    other_yaw = dyaw * cfg.yaw_scale_error + cfg.yaw_rate_bias * dt + noise_yaw
    if cfg.sigma_yaw_turn or cfg.turn_slip:
        turned = np.abs(dyaw)
        other_yaw += rng.normal(0.0, 1.0, ds.shape) * cfg.sigma_yaw_turn * np.sqrt(turned)
        u = rng.normal(0.0, 1.0, 2)
        other_xy = np.outer(turned * cfg.turn_slip, u / np.hypot(*u))

    def measured(f: float) -> tuple[np.ndarray, np.ndarray]:
        return (
            steps * (1.0 + f * cfg.scale_error) + noise_xy + other_xy,
            dyaw + f * cfg.heading_bias * ds + other_yaw,
        )

    f = _drift_factor(measured, truth, float(ds.sum()), cfg.drift) if cfg.drift > 0 else 1.0
    m_steps, m_dyaw = measured(f)
    odom = integrate(m_steps, m_dyaw)
    twist = np.zeros((len(times), 2))
    twist[1:, 0] = m_steps[:, 0] / np.maximum(dt, 1e-9)
    twist[1:, 1] = m_dyaw / np.maximum(dt, 1e-9)
    return odom, twist


MAX_FACTOR = 5.0  # on the configured scale error and heading bias, to reach a drift target


def _drift_factor(measured, truth: np.ndarray, length: float, drift: float) -> float:
    """The factor (bisection in [0, MAX_FACTOR]) on the systematic errors whose worst
    position error along the run is ``drift * length``. (The end error alone would be a poor
    target: an out-and-back route cancels much of a scale error.)"""

    def worst_error(f: float) -> float:
        odo = integrate(*measured(f), start=truth[0])
        return float(np.hypot(*(odo[:, :2] - truth[:, :2]).T).max())

    lo, hi = 0.0, MAX_FACTOR
    if worst_error(hi) < drift * length:
        return hi
    for _ in range(25):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if worst_error(mid) < drift * length else (lo, mid)
    return 0.5 * (lo + hi)
