"""Degenerate scan matches: a corridor pins the robot across its axis and in heading, but not
along the axis. Such a match must not write a confident edge along the weak direction; the
pose there has to come from elsewhere (odometry, or the graph's current estimate).
"""

from __future__ import annotations

import numpy as np


def weak_directions(
    information: np.ndarray, support: np.ndarray, max_sigma: float, min_support: float
) -> np.ndarray:
    """Unit translation directions ``(W, 2)`` (W = 0, 1 or 2, reference frame) the match does
    not fix: fewer than ``min_support`` matched points face them (an eigenvalue of ``support``,
    the sum of the matched normals' outer products, Zhang et al.'s degeneracy test in point
    units), or their marginal standard deviation exceeds ``max_sigma`` (m).

    The point count is the test that matters: a corridor's axis pinned by three points on a
    door jamb has information that looks certain, but one wrong pairing of those points slides
    the match by a door's width.
    """
    H = 0.5 * (information + information.T)
    try:
        cov = np.linalg.inv(H + 1e-9 * np.eye(3))
    except np.linalg.LinAlgError:
        return np.eye(2)
    if not np.isfinite(cov).all():
        return np.eye(2)
    var, vec = np.linalg.eigh(cov[:2, :2])
    few, fvec = np.linalg.eigh(0.5 * (support + support.T))
    return _orthonormal(np.vstack([vec[:, var > max_sigma**2].T, fvec[:, few < min_support].T]))


def without(information: np.ndarray, weak: np.ndarray) -> np.ndarray:
    """The information left for the other coordinates when the translation along each row of
    ``weak`` is unknown (Schur complement): no confidence at all along those directions."""
    out = 0.5 * (information + information.T)
    for u in weak:
        e = np.array([u[0], u[1], 0.0])
        He = out @ e
        denom = float(e @ He)
        if denom > 1e-12:
            out = out - np.outer(He, He) / denom
    return 0.5 * (out + out.T)


def heading_follows_pin(
    free: np.ndarray, pinned: np.ndarray, information: np.ndarray, weak: np.ndarray, k: float
) -> bool:
    """Whether a match re-run with its ``weak`` directions pinned turned away from the unpinned
    match by more than ``k`` standard deviations of its heading (``pinned``'s ``information``
    with the weak directions unknown, :func:`without`). Then the scans fix the heading only
    given a place along the direction they do not fix: at the pinned place the rotation took
    up what that direction should have moved (a few points on a door jamb at a lever arm turn
    the scan instead of sliding it), and the heading is no measurement either."""
    hr = float(without(information, weak)[2, 2])
    if hr <= 1e-12:
        return True
    turn = float(np.angle(np.exp(1j * (pinned[2] - free[2]))))
    return bool(abs(turn) * np.sqrt(hr) > k)


def pin(weak: np.ndarray, sigma: float) -> np.ndarray:
    """A (2, 2) translation prior information (1/m²) holding the weak directions to ``sigma``."""
    return sum((np.outer(u, u) for u in weak), np.zeros((2, 2))) / sigma**2


def _orthonormal(rows: np.ndarray, tol: float = 0.3) -> np.ndarray:
    """An orthonormal basis of the span of ``rows`` (unit 2-vectors), dropping near-repeats."""
    out: list[np.ndarray] = []
    for r in rows:
        v = r - sum(((r @ b) * b for b in out), np.zeros(2))
        n = float(np.hypot(v[0], v[1]))
        if n > tol:
            out.append(v / n)
    return np.array(out).reshape(-1, 2)
