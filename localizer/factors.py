"""GTSAM factors: the paper's wall model as one analytic CustomFactor per scan, range-bearing
factors for corners and column vertices, odometry and priors.

Wall model (Appendix eqs. 3-6, derived again because the printed ones have typos). The map wall
through a, b has the unit normal n = perp(b - a) / |b - a|, flipped so that it points from the
robot at t = (x, y) to the wall. Seen from pose (t, theta):

    rho   = n . (a - t)                    distance to the wall
    alpha = atan2(n_y, n_x) - theta        direction of the wall's normal in the robot frame

Neither changes when the robot moves along the wall: the model constrains distance and angle,
not the position alongside it. GTSAM's Pose2 retraction moves t by R(theta) v and theta by w, so

    d rho / d(v, w)   = (-n^T R(theta), 0)
    d alpha / d(v, w) = (0, 0, -1)

One CustomFactor holds every wall row of a scan (one Python callback instead of one per wall).
Each 2-row block is whitened by its own covariance and weighted by its own Huber weight, so an
outlier wall is down-weighted alone, as a robust noise model per wall would do.

A wall may carry an offset variable o (metres along its face normal n0 = perp(b - a) / |b - a|):
the wall as built is the model's wall moved to a + o n0. Then rho = n . (a + o n0 - t), so
d rho / d o = n . n0 = +-1 (the flip), and alpha does not depend on o. The offset separates map
error (one wall, consistently) from measurement noise (every scan, independently).
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np

from bimloc.localizer.associate import Association


def huber_weight(norm: np.ndarray, k: float) -> np.ndarray:
    return np.where(norm <= k, 1.0, k / np.maximum(norm, 1e-12))


def whiteners(covs: np.ndarray) -> np.ndarray:
    """(m, 2, 2) matrices W with W^T W = cov^-1 (inverse Cholesky factors)."""
    L = np.linalg.cholesky(covs)
    return np.linalg.inv(L)


def unit_normals(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """perp(b - a) / |b - a| per row (m, 2)."""
    d = b - a
    return np.stack([-d[:, 1], d[:, 0]], axis=1) / np.hypot(d[:, 0], d[:, 1])[:, None]


def wall_residuals(
    pose: np.ndarray, a: np.ndarray, b: np.ndarray, z: np.ndarray, offset: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Raw residuals (m, 2) = predicted - measured (rho, alpha), and their Jacobians (m, 2, 3)
    with respect to the Pose2 tangent (body-frame v, w). ``pose`` is (3,) or one per row;
    ``offset`` (m,) moves each wall along its face normal (see the module docstring)."""
    pose = np.broadcast_to(pose, (len(a), 3))
    n = unit_normals(a, b)
    rho = np.einsum("ij,ij->i", n, a - pose[:, :2])
    if offset is not None:
        rho = rho + offset
    flip = np.where(rho < 0, -1.0, 1.0)
    n, rho = n * flip[:, None], rho * flip
    alpha = np.arctan2(n[:, 1], n[:, 0]) - pose[:, 2]
    e = np.stack([rho - z[:, 0], (alpha - z[:, 1] + np.pi) % (2 * np.pi) - np.pi], axis=1)
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    H = np.zeros((len(a), 2, 3))
    H[:, 0, 0] = -(n[:, 0] * c + n[:, 1] * s)
    H[:, 0, 1] = -(-n[:, 0] * s + n[:, 1] * c)
    H[:, 1, 2] = -1.0
    return e, H


class WallRows:
    """Every wall row of one or more keyframes, as arrays; ``owner[i]`` is the keyframe (the
    position in the factor's key list) that row ``i`` belongs to."""

    def __init__(
        self,
        assocs: Sequence[Association],
        extra: np.ndarray,
        huber_k: float,
        owner: Sequence[int] | None = None,
        wall: Sequence[int] | None = None,
        sign: Sequence[float] | None = None,
    ) -> None:
        a = np.array([x.target[0] for x in assocs]).reshape(-1, 2)
        b = np.array([x.target[1] for x in assocs]).reshape(-1, 2)
        z = np.array([x.z for x in assocs]).reshape(-1, 2)
        n = unit_normals(a, b) if len(assocs) else np.zeros((0, 2))
        # the fit's covariance plus the map's own uncertainty (diagonal, rho and alpha)
        W = whiteners(np.array([x.cov for x in assocs]) + np.diag(extra))
        self.k = huber_k
        # per-row constants of ``residuals``, one contiguous row each: normal, first end, measurement,
        # both normal directions' angles, whitener entries W00 W01 W10 W11 (all a row needs:
        # ``stacked`` joins these two arrays only)
        n0, n1 = n[:, 0], n[:, 1]
        ends = [a[:, 0], a[:, 1], z[:, 0], z[:, 1]]
        angles = [np.arctan2(n1, n0), np.arctan2(-n1, -n0)]
        self._c = np.stack([n0, n1, *ends, *angles] + [W[:, i, j] for i in (0, 1) for j in (0, 1)])
        W00, W01, W10, W11 = self._c[8:]
        self._whitening = np.stack([W00, W00, -W01, W10, W10, -W11, W00, W10], axis=1)
        self._map(owner, wall, sign)

    def _map(
        self,
        owner: Sequence[int] | None,
        wall: Sequence[int] | None,
        sign: Sequence[float] | None,
    ) -> None:
        """Set which keyframe owns each row and which offset variable moves it (see ``mapped``)."""
        m = len(self)
        self.owner = np.zeros(m, dtype=int) if owner is None else np.asarray(owner, dtype=int)
        # row -> its wall's offset variable (position in the factor's offset keys), -1: none
        self.wall = np.full(m, -1) if wall is None else np.asarray(wall, dtype=int)
        # row -> +-1: the row's face moves by sign * offset along its own normal (two faces of
        # one wall share its offset; the far side's normal points the other way)
        self.sign = np.ones(m) if sign is None else np.asarray(sign, dtype=float)
        self._var = np.maximum(self.wall, 0)
        self._scale = np.where(self.wall >= 0, self.sign, 0.0)
        self._one = np.ones(len(self.wall))

    def __len__(self) -> int:
        """The number of rows (walls seen)."""
        return self._c.shape[1]

    def _copy(self) -> WallRows:
        """A shallow copy (``copy.copy`` costs more than the rows' arithmetic here)."""
        out = object.__new__(WallRows)
        out.__dict__.update(self.__dict__)
        return out

    def mapped(
        self,
        owner: Sequence[int] | None = None,
        wall: Sequence[int] | None = None,
        sign: Sequence[float] | None = None,
    ) -> WallRows:
        """The same rows owned by other keyframe positions and mapped onto other offset
        variables (the per-row constants are shared, not recomputed)."""
        out = self._copy()
        out._map(owner, wall, sign)
        return out

    @classmethod
    def stacked(
        cls,
        parts: Sequence[WallRows],
        owner: Sequence[int] | None = None,
        wall: Sequence[int] | None = None,
        sign: Sequence[float] | None = None,
    ) -> WallRows:
        """The rows of several ``WallRows`` (same noise settings) one after another, each
        row's constants as computed once; owner, offset mapping and sign (over the stacked
        rows) as ``mapped`` takes them."""
        out = parts[0]._copy()
        out._whitening = np.concatenate([p._whitening for p in parts])
        out._c = np.concatenate([p._c for p in parts], axis=1)
        out._map(owner, wall, sign)
        return out

    def residuals(
        self, poses: np.ndarray, offsets: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The residuals the wall factor evaluates: whitened residuals (m,) of rho and of alpha, Huber
        weights (m,), and what ``jacobians`` takes: each row's pose (m, 3) and which side of
        its wall it sees (m,) (+-1)."""
        n0, n1, a0, a1, z0, z1, alpha_pos, alpha_neg, W00, W01, W10, W11 = self._c
        P = np.atleast_2d(poses)[self.owner]
        rho = n0 * (a0 - P[:, 0]) + n1 * (a1 - P[:, 1])
        if offsets is not None and len(offsets):
            rho = rho + np.asarray(offsets)[self._var] * self._scale
        neg = rho < 0
        flip = np.where(neg, -1.0, 1.0)
        e0 = rho * flip - z0
        e1 = (np.where(neg, alpha_neg, alpha_pos) - P[:, 2] - z1 + np.pi) % (2 * np.pi) - np.pi
        ew0, ew1 = W00 * e0 + W01 * e1, W10 * e0 + W11 * e1
        return ew0, ew1, huber_weight(np.hypot(ew0, ew1), self.k), P, flip

    def jacobians(self, P: np.ndarray, flip: np.ndarray) -> np.ndarray:
        """The whitened Jacobian entries (m, 8): d(rho, alpha) / d(v_x, v_y, w) row by row, then
        d / d offset, from ``residuals``' rows' poses and sides."""
        n0, n1 = self._c[0], self._c[1]
        c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
        nf0, nf1 = n0 * flip, n1 * flip
        h0, h1 = -(nf0 * c + nf1 * s), -(-nf0 * s + nf1 * c)
        fs = flip * self.sign
        return self._whitening * np.stack([h0, h1, self._one, h0, h1, self._one, fs, fs], axis=1)


def wall_factor(keys: Sequence[int], rows: WallRows, offset_keys: Sequence[int] = ()) -> gtsam.CustomFactor:
    """One factor for all wall rows of the given keyframes (and the offset variables of their
    walls): one Python callback per linearisation, analytic Jacobians, per-row Huber weights."""
    keys, okeys = list(keys), list(offset_keys)
    m, k = len(rows), len(keys)
    read = _ValuesReader(keys, okeys)
    # all keys' Jacobian columns side by side (poses 3 each, offsets 1 each, one spare column
    # for the rows without an offset), filled by one scatter of ``WallRows.jacobians``' entries
    # and handed to GTSAM as column blocks; the nonzero places never change, so one buffer
    # serves every call (GTSAM copies the blocks)
    width = 3 * k + len(okeys) + 1
    r = 2 * np.arange(m)[:, None] + np.array([0, 0, 0, 1, 1, 1, 0, 1])
    col = 3 * rows.owner[:, None] + np.array([0, 1, 2, 0, 1, 2, 0, 0])
    col[:, 6:] = np.where(rows.wall >= 0, 3 * k + rows.wall, width - 1)[:, None]
    at = (r * width + col).reshape(-1)
    full = np.zeros((2 * m, width))

    # the optimiser evaluates the error at a step's values and, once the step is accepted,
    # linearises there again: the last evaluation is kept for that second call (recognised by
    # the values' bytes), and the Jacobians are only worked out where they are asked for
    last: dict = {"seen": None}

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        poses, offsets = read(values)
        seen = (poses.tobytes(), offsets.tobytes())
        if seen != last["seen"]:
            ew0, ew1, w, P, flip = rows.residuals(poses, offsets)
            sw = np.sqrt(w)
            out = np.empty(2 * m)
            out[0::2], out[1::2] = ew0 * sw, ew1 * sw
            last.update(seen=seen, out=out, sw=sw, P=P, flip=flip, J=None)
        if H is not None:
            if last["J"] is None:
                last["J"] = rows.jacobians(last["P"], last["flip"]) * last["sw"][:, None]
            full.put(at, last["J"])
            for j in range(k):
                H[j] = full[:, 3 * j : 3 * j + 3]
            for j in range(len(okeys)):
                H[k + j] = full[:, 3 * k + j : 3 * k + j + 1]
        return last["out"]

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2 * m), keys + okeys, error)


class _ValuesReader:
    """A factor's poses (k, 3) and 1-d vectors (its offsets) from ``gtsam.Values`` in two bulk
    calls instead of one call per key. The keys' places among the values' Pose2 and ``o``
    vectors are looked up once per key set (an optimiser hands the factor the same keys at
    every linearisation); keys that are not ``o`` symbols are read one by one."""

    def __init__(self, keys: list[int], okeys: list[int]) -> None:
        self.keys, self.okeys = keys, okeys
        self._bulk_offsets = bool(okeys) and all(k >> 56 == ord("o") for k in okeys)  # gtsam.Symbol's chr
        self._layout: list[int] | None = None
        self._at: tuple[np.ndarray, np.ndarray | None] = (np.zeros(0, int), None)

    def __call__(self, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray]:
        keys = list(values.keys())  # a list (gtsam 4.3) or a KeyVector (4.2)
        if keys != self._layout:
            self._layout = keys
            present = np.asarray(keys)
            poses = np.asarray(gtsam.utilities.allPose2s(values).keys())
            chars = present >> present.dtype.type(56)
            offs = present[chars == ord("o")] if self._bulk_offsets else None
            self._at = (
                np.searchsorted(poses, np.array(self.keys, dtype=poses.dtype)),
                None if offs is None else np.searchsorted(offs, np.array(self.okeys, dtype=offs.dtype)),
            )
        at_pose, at_offset = self._at
        poses = gtsam.utilities.extractPose2(values)[at_pose]
        if at_offset is not None:
            return poses, gtsam.utilities.extractVectors(values, "o")[at_offset, 0]
        return poses, np.array([values.atVector(key)[0] for key in self.okeys])


def robust(cov: np.ndarray, k: float) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(k), gtsam.noiseModel.Gaussian.Covariance(cov)
    )


def point_factor(pose_key: int, point_key: int, assoc: Association, extra: np.ndarray, k: float):
    """Range-bearing to a corner or column vertex (bearing first in GTSAM's measurement)."""
    r, bearing = assoc.z
    cov = np.array([[assoc.cov[1, 1], assoc.cov[1, 0]], [assoc.cov[0, 1], assoc.cov[0, 0]]]) + np.diag(extra)
    return gtsam.BearingRangeFactor2D(pose_key, point_key, gtsam.Rot2(bearing), r, robust(cov, k))


def corner_prior(
    point_key: int, offset_keys: Sequence[int], corner: np.ndarray, normals: np.ndarray, noise
) -> gtsam.CustomFactor:
    """The prior of a corner whose wall faces carry offsets: the corner stands where its faces
    stand, ``corner + N^-1 o`` (``normals`` N: one unit normal per face, rows; ``o`` their
    offsets), so a wall that stands elsewhere takes its corners with it instead of the corners
    pinning the pose to the model. One face: the corner moves along its normal."""
    N = np.atleast_2d(np.asarray(normals, float))
    M = np.linalg.inv(N) if len(N) == 2 else N.T  # (2, k): corner shift per metre of offset
    keys = [point_key, *offset_keys]
    corner = np.asarray(corner, float)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        o = np.array([values.atVector(k)[0] for k in offset_keys])
        if H is not None:
            H[0] = np.eye(2)
            for j in range(len(offset_keys)):
                H[1 + j] = -M[:, j : j + 1]
        return np.asarray(values.atPoint2(point_key)) - corner - M @ o

    return gtsam.CustomFactor(noise, keys, error)


def point_residual(pose: np.ndarray, point: np.ndarray, assoc: Association) -> np.ndarray:
    """(range, bearing) predicted - measured, for reporting."""
    d = point - pose[:2]
    pred = np.array([np.hypot(*d), np.arctan2(d[1], d[0]) - pose[2]])
    e = pred - assoc.z
    e[1] = (e[1] + np.pi) % (2 * np.pi) - np.pi
    return e
