"""Would the pose be known if one element stood elsewhere? The marginal covariance trusts every
face's offset prior (the model's as-built tolerance); where a single element is all that fixes
a direction, "the pose moved" and "that wall moved" cannot be told apart, and the honest
covariance is the one without that element. This module computes it.

Each face's information on the position (its wall rows at the current estimate, its offset
variable marginalised out with its robust prior's weight there) is summed per element; each
element is taken out of the marginal's information in turn, and what each removal adds to the
covariance (capped at the association's map-error gate: a wall that stood farther off would not
have been matched) is added to it. The rows of earlier
keyframes that the horizon has marginalised stay in; so this is a lower bound of the
dependence on one element, not an upper one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def face_information(
    J_xy: np.ndarray, J_o: np.ndarray, face: np.ndarray, n_faces: int, prior_info: np.ndarray
) -> np.ndarray:
    """(n_faces, 2, 2) information of each face on the position (storey frame).

    ``J_xy`` (m, 2, 2): whitened, robust-weighted wall rows' Jacobians with respect to the
    position of the row's pose, storey frame; ``J_o`` (m, 2): the same rows with respect to
    their face's offset; ``face`` (m,): each row's face; ``prior_info`` (n_faces,): the offset
    prior's information at the estimate (0 for a face without an offset: ``inf``)."""
    A = np.zeros((n_faces, 2, 2))
    B = np.zeros((n_faces, 2))
    c = np.zeros(n_faces)
    np.add.at(A, face, np.einsum("mri,mrj->mij", J_xy, J_xy))
    np.add.at(B, face, np.einsum("mri,mr->mi", J_xy, J_o))
    np.add.at(c, face, np.einsum("mr,mr->m", J_o, J_o))
    c = c + prior_info
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(np.isfinite(c)[:, None, None], B[:, :, None] * B[:, None, :] / c[:, None, None], 0.0)
    return A - np.nan_to_num(corr)


def point_information(
    H: np.ndarray, C: np.ndarray, point: np.ndarray, n_points: int, prior_info: np.ndarray
) -> np.ndarray:
    """(n_points, 2, 2) information of each map point (corner, column vertex) on the position:
    its range-bearing rows ``H`` (m, 2, 2, with respect to the position, storey frame) with
    covariances ``C`` (m, 2, 2), the point variable marginalised with its prior's information
    ``prior_info`` (n_points,) at the estimate: A - A (A + P)^-1 A."""
    A = np.zeros((n_points, 2, 2))
    np.add.at(A, point, np.einsum("mri,mrs,msj->mij", H, np.linalg.inv(C), H))
    P = prior_info[:, None, None] * np.eye(2)
    return A - A @ np.linalg.solve(A + P, A)


def without_one(cov_xy: np.ndarray, infos: Sequence[np.ndarray], cap_sigma: float) -> np.ndarray:
    """The position covariance if any one element may stand elsewhere: ``cov_xy`` plus, for each
    element, how much less certain the position is without it (eigenvalues capped at
    ``cap_sigma`` squared). A direction two elements fix stays as it was; one that a
    single element fixes grows to what the rest (odometry, the others) knows."""
    try:
        info = np.linalg.inv(cov_xy)
    except np.linalg.LinAlgError:
        return cov_xy
    floor = 1.0 / cap_sigma**2
    out = cov_xy.copy()
    for I_e in infos:
        w, v = np.linalg.eigh(info - I_e)
        grow = (v * (1.0 / np.maximum(w, floor))) @ v.T - cov_xy
        wg, vg = np.linalg.eigh((grow + grow.T) / 2)
        out += (vg * np.maximum(wg, 0.0)) @ vg.T
    w, v = np.linalg.eigh(out)
    return (v * np.minimum(w, cap_sigma**2)) @ v.T
