"""mapping/compare.py's own pieces, without a SLAM run: the robust offset mode and withholding
every verdict when the map is too weakly tied to the model."""

from __future__ import annotations

import numpy as np
import shapely

from bimloc.mapping import compare
from bimloc.mapping.compare import Comparison, ElementResult, withhold


def test_the_dominant_offset_ignores_furniture_in_front_of_part_of_a_wall() -> None:
    wall = np.full(12, 0.21) + np.linspace(-0.01, 0.01, 12)  # the wall stands 21 cm off
    furniture = np.full(5, -0.35)  # a cupboard in front of part of it
    mask = compare._dominant(np.concatenate([wall, furniture]), 0.04)
    assert mask[:12].all() and not mask[12:].any()


def element(status: str) -> ElementResult:
    return ElementResult(
        "G", "urn:e", "IfcWall", "wall_face", status, np.array([0.2, 0.0]), 0.01, 0.8, [], ""
    )


def test_withhold_makes_every_element_unobserved_and_says_why() -> None:
    cmp = Comparison([element("displaced"), element("absent")], [shapely.Point(0, 0).buffer(0.3)])
    out = withhold(cmp, "alignment too weak")
    assert [e.status for e in out.elements] == ["unobserved", "unobserved"]
    assert all(e.reason == "alignment too weak" and not e.offset.any() and e.angle == 0 for e in out.elements)
    assert out.unmodelled == cmp.unmodelled and cmp.elements[0].status == "displaced"
