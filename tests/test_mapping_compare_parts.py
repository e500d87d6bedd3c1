"""mapping/compare.py's own pieces, without a SLAM run: the robust offset mode, withholding
every verdict when the map is too weakly tied to the model, and one verdict from an element's
faces."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from bimloc.mapping import compare
from bimloc.mapping.compare import Comparison, ElementResult, withhold
from bimloc.mapping.config import CompareConfig
from bimloc.query.features import MapFeature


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


def test_a_face_seen_from_distrusted_keyframes_does_not_block_the_others() -> None:
    """A wall moved 0.30 m: two faces seen from trusted keyframes say so, a third stretch seen
    mostly from keyframes the cross-check distrusts is 0.19 m the other way (the map's error
    there). The trusted faces decide; with all three distrusted there is no verdict."""
    from bimloc.mapping.surfaces import Surface, SurfaceResult

    f = MapFeature("urn:f", "wall_face", LineString([(0, 0), (12, 0)]), "urn:W", "W", "IfcWall")
    n = np.array([0.0, -1.0])

    def face(x0: float, off: float, distrust: float) -> tuple[Surface, SurfaceResult]:
        r = SurfaceResult("displaced", offset=off, normal=n, coverage=1.0, hit_bins=60, distrust=distrust)
        return Surface(f, np.array([x0, 0.0]), np.array([x0 + 4, 0.0]), n), r

    cfg = CompareConfig()
    status, vec, *_ = compare._element([face(0, -0.30, 0.0), face(4, -0.31, 0.0), face(8, 0.19, 0.9)], cfg)
    assert status == "displaced" and vec == pytest.approx([0.0, 0.305], abs=0.006)
    status, *_, why = compare._element([face(0, -0.30, 0.9), face(4, -0.31, 0.9), face(8, 0.19, 0.9)], cfg)
    assert status == "unobserved" and why
