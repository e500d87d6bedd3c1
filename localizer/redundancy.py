"""Would the pose be known if one element stood elsewhere? The marginal covariance trusts every
face's offset prior and every map point's prior (the model's as-built tolerance); where a single
element is all that fixes a direction, "the pose moved" and "that wall moved" cannot be told
apart, and the honest covariance is the one without that element's priors.

A face with an offset variable, or a corner or column vertex with its point variable, ties the
pose to the map only through its prior: its measurements alone say where the robot is relative
to the face, not where the face is. So taking an element out means taking out its priors, and
what it told the robot before is taken out too: the horizon's carried marginal is kept once per
element as it would be had that element's priors never been there (its *alternative*), so a
wall that fixed the pose 30 m ago, then left the view, still counts as the one the pose rests on
(the estimate may have followed it all the way). This module does the dense linear algebra:
each graph is small (a dozen poses, a few dozen offsets and points).

Every element is taken out in turn; what each removal adds to the position covariance (capped
at the association's map-error gate: a wall that stood farther off would not have been matched)
is added to it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable

import numpy as np

DIMS = {"x": 3, "o": 1, "l": 2}  # pose, wall offset, map point (gtsam symbol characters)


def layout(keys: Iterable[int]) -> tuple[dict[int, slice], int]:
    """Each key's columns in a dense information matrix, and the matrix's size."""
    out: dict[int, slice] = {}
    n = 0
    for k in keys:
        d = DIMS[chr(k >> 56)]  # a gtsam Symbol's character is its key's top byte
        out[k] = slice(n, n + d)
        n += d
    return out, n


def updated_blocks(
    S: np.ndarray, cols: slice, touched: np.ndarray, D: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The ``cols`` block of (H + D[e])^-1 for each change D[e] ((k, n, n), nonzero only on the
    columns ``touched[e]`` ((k, n) bool)) from S = H^-1, by Woodbury: only |J| x |J| work per
    element instead of inverting the whole horizon again, all elements in one stacked solve
    (each padded to the largest |J| with zero change, which leaves its block as it is). Returns
    the blocks and whether each is a covariance (finite, positive definite)."""
    c = np.arange(cols.start, cols.stop)
    k, size = len(D), touched.sum(axis=1)
    m = int(size.max(initial=0))
    Scc = S[np.ix_(c, c)]
    if m == 0:
        return np.broadcast_to(Scc, (k, len(c), len(c))).copy(), np.ones(k, bool)
    J = np.argsort(~touched, axis=1, kind="stable")[:, :m]  # touched columns first, in order
    valid = np.arange(m)[None, :] < size[:, None]
    rows = np.arange(k)[:, None, None]
    DJ = D[rows, J[:, :, None], J[:, None, :]] * (valid[:, :, None] & valid[:, None, :])
    SJJ = S[J[:, :, None], J[:, None, :]]
    ScJ = S[c[None, :, None], J[:, None, :]]
    A = np.eye(m) + SJJ @ DJ
    T = np.full((k, m, len(c)), np.nan)
    try:
        T = np.linalg.solve(A, ScJ.transpose(0, 2, 1))
    except np.linalg.LinAlgError:  # one is singular: the others one by one
        for e in range(k):
            with contextlib.suppress(np.linalg.LinAlgError):
                T[e] = np.linalg.solve(A[e], ScJ[e].T)
    C = Scc - ScJ @ DJ @ T
    C = (C + C.transpose(0, 2, 1)) / 2
    ok = np.isfinite(C).all(axis=(1, 2))
    C[~ok] = np.eye(len(c))
    ok &= (np.linalg.eigvalsh(C) > 0).all(axis=1)
    return C, ok


def schur(H: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The information left on the columns ``keep`` once the others are eliminated (``H``:
    (n, n) or a stack (k, n, n))."""
    out = np.ones(H.shape[-1], bool)
    out[keep] = False
    drop = np.flatnonzero(out)  # the other columns, ascending
    Hkk, Hkd = H[..., keep[:, None], keep[None, :]], H[..., keep[:, None], drop[None, :]]
    if not len(drop):
        return Hkk
    Hdd = H[..., drop[:, None], drop[None, :]] + 1e-9 * np.eye(len(drop))
    return Hkk - Hkd @ np.linalg.solve(Hdd, np.swapaxes(Hkd, -1, -2))


def block_covariance(H: np.ndarray, cols: slice) -> np.ndarray | None:
    """The covariance of the columns ``cols`` (None where ``H`` is singular)."""
    E = np.zeros((len(H), cols.stop - cols.start))
    E[cols, :] = np.eye(cols.stop - cols.start)
    try:
        X = np.linalg.solve(H, E)
    except np.linalg.LinAlgError:
        return None
    C = X[cols, :]
    return (C + C.T) / 2 if np.all(np.isfinite(C)) else None


def without_one(cov_xy: np.ndarray, others: np.ndarray, cap_sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """The position covariance if any one element may stand elsewhere: ``cov_xy`` plus, for each
    element, how much less certain the position is without it (``others`` (k, 2, 2): the
    position covariance without that element, eigenvalues capped at ``cap_sigma`` squared).
    Returns it and each element's growth (the largest eigenvalue added, m^2)."""
    w, v = np.linalg.eigh(others)
    capped = (v * np.minimum(np.maximum(w, 0.0), cap_sigma**2)[:, None, :]) @ v.transpose(0, 2, 1)
    wg, vg = np.linalg.eigh(capped - cov_xy)
    wg = np.maximum(wg, 0.0)
    out = cov_xy + ((vg * wg[:, None, :]) @ vg.transpose(0, 2, 1)).sum(axis=0)
    w, v = np.linalg.eigh(out)
    return (v * np.minimum(w, cap_sigma**2)) @ v.T, wg.max(axis=1, initial=0.0)
