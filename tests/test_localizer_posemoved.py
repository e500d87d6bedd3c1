"""The estimate may have followed a wall that stands elsewhere while nothing in view could tell
(references that disagree, the guess siding with the wrong one). When a face never seen
before misfits there, the horizon also solves from the pose moved to where that face fits (the
whole horizon translated, every offset with its measurements), and keeps the lower total cost:
once the references that agree outnumber the ones the pose followed, the estimate goes with
them. A face first seen through its corner counts its misfit from the corner."""

from __future__ import annotations

import numpy as np
import shapely
from test_localizer_twostarts import _seen as _wall

from bimloc.core import se2
from bimloc.localizer.associate import Association
from bimloc.localizer.config import HorizonConfig, NoiseConfig
from bimloc.localizer.horizon import Horizon
from bimloc.query.features import MapFeature

# a room, the robot at x = 3 facing +x, y fixed by the south wall (y = -2). The west wall
# (x = 0) and a partition ahead (x = 4.5) stand where the model draws them; the east wall
# (x = 6) stands 0.27 m east of its model and a pillar's face behind the robot (x = 1.5) 0.2 m
# east. The guess is 0.2 m west of the truth: from it the pillar fits, the west wall seems
# 0.2 m off, the east wall 0.07 m. With these three, each pose leaves two misfits and the one
# at the guess costs least: nothing in view tells the truth
WEST = ((0.0, -3.0), (0.0, 3.0))
EAST = ((6.0, -3.0), (6.0, 3.0))
PILLAR = ((1.5, 0.5), (1.5, 1.5))
SOUTH = ((-1.0, -2.0), (7.0, -2.0))
PARTITION = ((4.5, -2.0), (4.5, -0.8))  # meets the south wall at (4.5, -2)
ERROR = np.array([-0.2, 0.0, 0.0])  # the guess minus the truth


def _corner(truth: np.ndarray, point: tuple, faces: tuple[tuple[str, tuple], ...]) -> Association:
    """The corner at ``point`` (world, m, where it stands and where the model draws it) where
    ``faces`` (name, model endpoints) meet, seen from ``truth``."""
    p = np.array(point, float)
    seen = se2.to_frame(truth, p[None, :])
    r = float(np.hypot(*seen[0]))
    normals = []
    for name, model in faces:
        a, b = np.array(model, float)
        d = b - a
        normals.append((name, np.array([-d[1], d[0]]) / np.hypot(*d), f"urn:e{name}"))
    return Association(
        MapFeature("urn:corner", "corner", shapely.Point(point), "urn:ecorner", "G", "IfcWall"),
        "corner",
        np.array([r, float(np.arctan2(seen[0, 1], seen[0, 0]))]),
        np.diag([1e-4, 1e-5]),
        p,
        "corner",
        seen,
        tuple(normals),
    )


def _drive(frames: list) -> tuple[np.ndarray, np.ndarray, dict[str, float], np.ndarray]:
    """Keyframes 0.1 m apart along +x from x = 3, each seeing what ``frames[i]`` (a function
    of the true pose) gives, the first from the guess ``ERROR`` off. Returns the last pose,
    its truth, the face offsets and the last pose's reported covariance (storey frame)."""
    h = Horizon(NoiseConfig(), HorizonConfig())
    guess = truth = None
    for i, seen in enumerate(frames):
        truth = np.array([3.0 + 0.1 * i, 0.0, 0.0])
        guess = truth + ERROR if guess is None else guess + np.array([0.1, 0.0, 0.0])
        h.add(i, float(i), truth - np.array([3.0, 0.0, 0.0]), guess, seen(truth))
        h.truncate()
        guess = h.optimise()
    return guess, truth, dict(h.offset_estimates), h.frames[-1].cov


def _room(truth: np.ndarray) -> list[Association]:
    return [
        _wall(truth, "west", WEST),
        _wall(truth, "east", EAST, (0.27, 0.0)),
        _wall(truth, "pillar", PILLAR, (0.2, 0.0)),
        _wall(truth, "south", SOUTH),
    ]


def test_three_references_that_disagree_leave_the_guess() -> None:
    pose, truth, offsets, _ = _drive([_room] * 3)
    assert abs(pose[0] - truth[0] - ERROR[0]) < 0.03
    assert abs(offsets["pillar"]) < 0.03


def test_a_third_reference_that_agrees_with_one_moves_the_pose() -> None:
    def partition(truth: np.ndarray) -> list[Association]:
        return [*_room(truth), _wall(truth, "partition", PARTITION)]

    pose, truth, offsets, _ = _drive([_room] * 3 + [partition] * 2)
    assert abs(pose[0] - truth[0]) < 0.03
    assert abs(offsets["west"]) < 0.03 and abs(offsets["partition"]) < 0.03
    assert abs(abs(offsets["east"]) - 0.27) < 0.03 and abs(abs(offsets["pillar"]) - 0.2) < 0.03


def test_a_face_first_seen_through_its_corner_counts_its_misfit() -> None:
    def corner(truth: np.ndarray) -> list[Association]:
        return [*_room(truth), _corner(truth, (4.5, -2.0), (("partition", PARTITION), ("south", SOUTH)))]

    def partition(truth: np.ndarray) -> list[Association]:
        return [*corner(truth), _wall(truth, "partition", PARTITION)]

    pose, truth, offsets, _ = _drive([_room] * 3 + [corner] + [partition] * 2)
    assert abs(pose[0] - truth[0]) < 0.03
    assert abs(offsets["west"]) < 0.03 and abs(offsets["partition"]) < 0.03
