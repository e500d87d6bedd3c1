"""A face never seen before that does not fit where the model draws it is either there with the
pose off, or standing elsewhere with the pose right. The horizon solves from both and keeps the
lower cost: a wall seen through glass moves its offset, not the pose; a guess that is off moves
the pose, not the walls that agree on it."""

from __future__ import annotations

import numpy as np
import shapely

from bimloc.core import se2
from bimloc.localizer.associate import Association, wall_prediction
from bimloc.localizer.config import HorizonConfig, NoiseConfig
from bimloc.localizer.horizon import Horizon
from bimloc.query.features import MapFeature


def _seen(truth: np.ndarray, name: str, model: tuple, shift: tuple = (0.0, 0.0)) -> Association:
    """The face ``model`` (world endpoints, m) matched to what the scan from ``truth`` shows:
    that face moved by ``shift`` (world, m). Each face is its own element."""
    target = np.array(model, float)
    stands = target + np.array(shift, float)
    rho, alpha, _ = wall_prediction(truth, stands[0], stands[1])
    feature = MapFeature(
        f"urn:{name}", "wall_face", shapely.LineString(target), f"urn:e{name}", "G", "IfcWall"
    )
    return Association(
        feature,
        "wall",
        np.array([rho, alpha]),
        np.diag([1e-4, 1e-5]),
        target,
        name,
        se2.to_frame(truth, stands),
    )


def _solve(guess: np.ndarray, assocs: list[Association]) -> tuple[np.ndarray, dict[str, float]]:
    """One keyframe at ``guess``, as the localizer builds it; the pose and the face offsets."""
    h = Horizon(NoiseConfig(), HorizonConfig())
    h.add(0, 0.0, np.zeros(3), guess, assocs)
    return h.optimise(), dict(h.offset_estimates)


def test_a_wall_seen_through_glass_moves_its_offset_not_the_pose() -> None:
    # the model's glass wall at y = 0 is see-through: the scan shows the wall 0.45 m behind it,
    # and the guess (within the initial prior) is 7 cm off towards it, so the misfit is 0.52 m
    truth = np.array([0.0, -2.0, 0.0])
    guess = truth + np.array([0.03, 0.07, 0.0])
    glass = _seen(truth, "glass", ((-3.0, 0.0), (3.0, 0.0)), shift=(0.0, 0.45))
    side = _seen(truth, "side", ((4.0, -4.0), (4.0, 1.0)))
    pose, offsets = _solve(guess, [glass, side])
    assert abs(pose[1] - truth[1]) < 0.1  # the pose stays near the guess
    assert abs(abs(offsets["glass"]) - 0.45) < 0.1  # the glass face stands elsewhere


def test_walls_that_agree_on_an_off_guess_move_the_pose() -> None:
    # the guess is 0.4 m off in y; the walls north and south are where the model draws them,
    # the third one stands 0.4 m south of its model, so from the guess it seems to fit
    truth = np.array([0.0, 0.0, 0.0])
    guess = truth + np.array([0.02, 0.4, 0.0])
    north = _seen(truth, "north", ((-3.0, 2.0), (3.0, 2.0)))
    south = _seen(truth, "south", ((-3.0, -2.0), (3.0, -2.0)))
    moved = _seen(truth, "moved", ((4.0, 3.0), (6.0, 3.0)), shift=(0.0, -0.4))
    side = _seen(truth, "side", ((7.0, -4.0), (7.0, 4.0)))
    pose, offsets = _solve(guess, [north, south, moved, side])
    assert np.hypot(*(pose[:2] - truth[:2])) < 0.05
    assert abs(offsets["north"]) < 0.05 and abs(offsets["south"]) < 0.05
    assert abs(abs(offsets["moved"]) - 0.4) < 0.05
