"""The moving horizon on its own: odometry alone reproduces the odometry chain from the initial
pose, dropping keyframes keeps what they knew, the variable keys never collide, and what it
keeps per map object stays within what it can still use."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
import shapely
from test_localizer_twostarts import _seen

from bimloc.core import se2
from bimloc.localizer.associate import Association
from bimloc.localizer.config import AssociateConfig, HorizonConfig, NoiseConfig
from bimloc.localizer.horizon import Horizon, Keyframe, L, X, odometry_sigmas, offset_key
from bimloc.query.features import MapFeature

START = np.array([1.0, 2.0, 0.3])
NUDGE = np.array([0.05, -0.05, 0.01])  # the guess is a little off, as a real one is


def chain(n: int) -> list[np.ndarray]:
    """Odometry poses of a robot driving 0.5 m and turning 0.1 rad per step (odometry frame)."""
    out = [np.array([5.0, -3.0, 1.0])]
    for _ in range(n - 1):
        out.append(se2.compose(out[-1], np.array([0.5, 0.0, 0.1])))
    return out


def drive(h: Horizon, odom: list[np.ndarray]) -> list[np.ndarray]:
    est = []
    for i, o in enumerate(odom):
        guess = START if i == 0 else se2.compose(est[-1], se2.between(odom[i - 1], o)) + NUDGE
        h.add(i, float(i), o, guess, [])
        est.append(h.optimise())
        h.truncate()
    return est


def expected(odom: list[np.ndarray]) -> list[np.ndarray]:
    return [se2.compose(START, se2.between(odom[0], o)) for o in odom]


def test_odometry_alone_follows_the_chain_from_the_initial_pose() -> None:
    odom = chain(6)
    est = drive(Horizon(NoiseConfig(), HorizonConfig(covariance=False)), odom)
    for got, want in zip(est, expected(odom), strict=True):
        assert np.allclose(got[:2], want[:2], atol=1e-6) and abs(se2.wrap(got[2] - want[2])) < 1e-6


def test_dropped_keyframes_leave_their_knowledge_behind() -> None:
    """A horizon of at most 4 poses (drops in batches of 2) ends where the unbounded one does,
    and the uncertainty it reports grows along the chain instead of resetting."""
    odom = chain(12)
    cfg = HorizonConfig(min_poses=2, max_poses=4, drop_batch=2)
    h = Horizon(NoiseConfig(), cfg)
    est = drive(h, odom)
    assert len(h.frames) <= cfg.max_poses
    assert np.allclose(est[-1][:2], expected(odom)[-1][:2], atol=1e-6)
    assert h.frames[-1].cov is not None
    first = Horizon(NoiseConfig(), cfg)
    drive(first, odom[:2])
    assert np.trace(h.frames[-1].cov[:2, :2]) > np.trace(first.frames[-1].cov[:2, :2])


def test_keys_of_poses_points_and_offsets_are_distinct() -> None:
    keys = {X(3), L(3), offset_key(3)}
    assert len(keys) == 3
    assert gtsam.Symbol(offset_key(7)).chr() == ord("o") and gtsam.Symbol(offset_key(7)).index() == 7


def test_odometry_sigmas_grow_with_distance_and_turn() -> None:
    cfg = NoiseConfig()
    still = odometry_sigmas(np.zeros(3), cfg)
    assert np.allclose(still, cfg.odom_floor)
    moved = odometry_sigmas(np.array([2.0, 0.0, 0.5]), cfg)
    assert np.all(moved >= still) and moved[0] == cfg.odom_translation * 2.0


# -- a corridor of 2 m bays: a wall face each side and a corner on the north face per bay ------
BAY = 2.0  # m
HALF_WIDTH = 1.2  # m
SIGHT = 4.0  # m: faces and corners within this distance along the corridor are seen


def _corridor_sight(pose: np.ndarray, bays: int) -> list[Association]:
    """What a robot at ``pose`` (on the corridor's axis) matches: every face and corner within
    ``SIGHT``, exactly where the model draws them (``_seen``: each face an element of its own,
    its corner on the north face's element)."""
    out = []
    for k in range(bays):
        x0 = k * BAY
        if x0 + BAY < pose[0] - SIGHT or x0 > pose[0] + SIGHT:
            continue
        for side, y in (("s", -HALF_WIDTH), ("n", HALF_WIDTH)):
            out.append(_seen(pose, f"face-{side}{k}", ((x0, y), (x0 + BAY, y))))
        corner = np.array([x0 + 0.5 * BAY, HALF_WIDTH])
        d = corner - pose[:2]
        z = np.array([np.hypot(*d), se2.wrap(np.arctan2(d[1], d[0]) - pose[2])])
        f = MapFeature(f"urn:corner{k}", "corner", shapely.Point(corner), f"urn:eface-n{k}", "G", "IfcWall")
        faces = ((f"face-n{k}", np.array([0.0, 1.0]), f"urn:eface-n{k}"),)
        out.append(
            Association(
                f, "corner", z, np.diag([1e-4, 1e-5]), corner, f.iri, se2.to_frame(pose, corner[None]), faces
            )
        )
    return out


def _corridor_run(path: list[np.ndarray], bays: int) -> tuple[list[Keyframe], list[int]]:
    """The localizer's steps (add, truncate, score what left, optimise, score) along ``path``
    (truth = odometry; the guess a little off): every keyframe, and after each step how many
    entries the horizon's per-name tables hold."""
    h = Horizon(NoiseConfig(), HorizonConfig())
    h.explained = AssociateConfig().distance_gate
    frames, sizes = [], []
    for i, pose in enumerate(path):
        guess = pose + (NUDGE if i % 2 else -NUDGE) * 0.2
        kf = h.add(i, float(i), pose, guess, _corridor_sight(pose, bays))
        for done in h.truncate():
            h.score(done)
        h.optimise()
        h.score(kf)
        frames.append(kf)
        tables = (h.points, h.point_faces, h.normals, h.elements_of, h._seen_at, h._priors)
        sizes.append(sum(len(t) for t in tables))
    return frames, sizes


def test_a_long_run_keeps_only_what_its_horizon_can_use(monkeypatch: pytest.MonkeyPatch) -> None:
    """Out along a 120 m corridor and back: the tables of points, faces and cached priors hold
    what the horizon and its face memory can still read, not all 180 objects passed, and
    forgetting the rest changes no estimate and no covariance (each object is seen again on
    the way back, built again from its association)."""
    bays, step, cfg = 60, 0.5, HorizonConfig()
    out = [np.array([x, 0.0, 0.0]) for x in np.arange(0.0, bays * BAY, step)]
    turn = [np.array([out[-1][0], 0.0, a]) for a in np.linspace(0.3, np.pi, 10)]
    back = [np.array([x, 0.0, np.pi]) for x in np.arange(out[-1][0] - step, 0.0, -step)]
    frames, sizes = _corridor_run(out + turn + back, bays)
    # a corner has 4 entries (position, faces, elements, prior), a face 4 (normal, elements,
    # when last seen, prior); within reach: in sight of the horizon's keyframes or remembered
    per_bay = 4 + 2 * 4
    reach = 2 * SIGHT + cfg.face_memory + cfg.max_poses * step  # m of corridor
    bound = (int(np.ceil(reach / BAY)) + 1) * per_bay
    assert max(sizes) <= bound < bays * per_bay / 3, (
        f"the tables grew to {max(sizes)} entries (bound {bound})"
    )
    # the same drive with nothing forgotten
    monkeypatch.setattr(Horizon, "_forget", lambda self, dropped: None)
    kept, grown = _corridor_run(out + turn + back, bays)
    assert max(grown) == bays * per_bay  # (everything passed, as the tables held it before)
    for a, b in zip(frames, kept, strict=True):
        assert np.array_equal(a.estimate, b.estimate) and np.array_equal(a.online, b.online)
        assert np.array_equal(a.cov, b.cov) and a.residual == b.residual
