"""The robot map on the ten shared real models (skipped where ../shared/data is absent).

Each model's map is built once per session (module-scoped fixture). Thresholds are fractions
where real models are imperfect (walls hidden inside others, connections recorded between walls
that do not touch at the cut height); every miss is listed in the failure message.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import real_model_params
from test_ingest_map_checks import (
    axis_by_hand,
    check_columns,
    check_corners,
    door_gap_report,
    faces_of,
    summed,
    two_sided_report,
)

from bimloc import ontology
from bimloc.ingest.robotmap import build_map
from bimloc.ontology.shacl import validate

pytestmark = pytest.mark.slow  # ten models meshed once each: ~30 s of CPU


@pytest.fixture(scope="module", params=real_model_params())
def model(request):
    import ifcopenshell
    import ifcopenshell.util.unit

    path = request.param
    f = ifcopenshell.open(str(path))
    return path.stem, f, float(ifcopenshell.util.unit.calculate_unit_scale(f)), build_map(f, path.stem)


def test_map_is_shacl_valid(model):
    _name, _f, _scale, result = model
    ok, report = validate(result.ntriples)
    assert ok, report[:3000]


def test_storey_elevations_in_metres(model):
    _name, f, scale, result = model
    for sm in result.storeys:
        if sm.storey.synthetic_for is not None:
            continue
        storey = f.by_id(sm.storey.step_id)
        assert sm.storey.elevation == pytest.approx((storey.Elevation or 0.0) * scale, abs=1e-6)


def test_wall_faces_lie_along_axes_computed_by_hand(model):
    """Storey frames right: each wall's faces are parallel to, and within a wall thickness of,
    its Axis as resolved here by hand through the placement chain."""
    _name, _f, scale, result = model
    checked = 0
    for sm in result.storeys:
        for i, el in enumerate(sm.elements):
            faces = faces_of(sm, i)
            axis = axis_by_hand(el.entity, sm.storey.matrix, scale) if faces else None
            if axis is None or np.linalg.norm(axis[1] - axis[0]) < 1.0:
                continue
            d = (axis[1] - axis[0]) / np.linalg.norm(axis[1] - axis[0])
            for line in faces:
                c = np.asarray(line.coords)
                if line.length < 0.5 or len(c) != 2:
                    continue
                u = (c[-1] - c[0]) / line.length
                assert abs(u @ d) > 0.99, f"{sm.iris[i]}: face not parallel to its axis"
                off = np.abs((c - axis[0]) @ np.array([-d[1], d[0]]))
                assert off.max() < 0.8, f"{sm.iris[i]}: face {off.max():.2f} m from its axis"
                along = (c - axis[0]) @ d
                span = float(np.linalg.norm(axis[1] - axis[0]))
                assert along.min() > -0.8 and along.max() < span + 0.8, (
                    f"{sm.iris[i]}: face beyond its axis ends"
                )
                checked += 1
    walls = sum(len(sm.faces) for sm in result.storeys)
    assert checked >= 2 or walls == 0, "too few faces to check the frames with"  # not vacuous


def assert_share(report: tuple[int, int, list[str]], share: float, what: str, none: str) -> None:
    checked, good, problems = report
    if checked == 0:
        pytest.skip(none)
    assert good >= share * checked, f"{what} {good}/{checked}: " + "; ".join(problems[:10])


def test_walls_two_sided(model):
    name, _f, _scale, result = model
    report = summed([two_sided_report(sm) for sm in result.storeys])
    assert_share(report, 0.75, f"{name}: walls two-sided", "no straight rectangular wall cuts to check")


def test_shared_corners(model):
    name, f, _scale, result = model
    for sm in result.storeys:
        check_corners(sm)
    # connections the model records between two walls that both show faces in one storey
    wanted = realised = 0
    for sm in result.storeys:
        with_faces = {sm.elements[x.owner].entity.id() for x in sm.faces}
        got = {rel for c in sm.corners for rel in c.connections}
        for rel in f.by_type("IfcRelConnectsPathElements"):
            if {rel.RelatingElement.id(), rel.RelatedElement.id()} <= with_faces:
                wanted += 1
                realised += f"{ontology.model_base(name)}IfcRelConnectsPathElements_{rel.id()}" in got
    assert realised >= 0.6 * wanted, f"{realised}/{wanted} IFC wall connections realised as corners"


def test_door_gaps(model):
    name, f, _scale, result = model
    doors = [d for d in f.by_type("IfcDoor") if d.FillsVoids]
    report = summed([door_gap_report(sm, doors) for sm in result.storeys])
    assert_share(report, 0.9, f"{name}: door gaps", "no door in a mapped wall at the cut height")


def test_columns_closed(model):
    name, f, _scale, result = model
    for sm in result.storeys:
        check_columns(sm)
    columns = sum(len(sm.columns) for sm in result.storeys)
    if f.by_type("IfcColumn"):
        assert columns >= 1, f"{name}: columns in the model, none in the map"


def test_summary_counts_match_the_triples(model):
    _name, _f, _scale, result = model
    s = result.summary
    assert s["triples"] == result.ntriples.count(b"\n")
    wkt = result.ntriples.count(b"^^<http://www.opengis.net/ont/geosparql#wktLiteral>")
    assert wkt == sum(s["features"].values())


# --- the traps of ../shared/data/ifc/README.md ------------------------------------------------


def test_models_without_storeys_get_a_synthetic_one(model):
    _name, f, _scale, result = model
    synthetic = [sm for sm in result.storeys if sm.storey.synthetic_for is not None]
    if f.by_type("IfcBuildingStorey"):
        assert all(sm.elements for sm in synthetic)  # only for elements outside any storey
        return
    assert synthetic and "(no storey)" in synthetic[0].storey.label
    assert ontology.SYNTHETIC_FOR.encode() in result.ntriples
    assert sum(len(sm.columns) for sm in synthetic) >= 20  # structural_basic: its columns


def test_units_feet_and_mm(model):
    name, _f, scale, result = model
    if name == "wall_door_columnt_rgb4x3":
        levels = {sm.storey.label: sm.storey.elevation for sm in result.storeys}
        assert levels["L2"] == pytest.approx(12 * 0.3048)
        # the one door is 3.33 ft wide: the minimum face length follows it in metres
        assert result.storeys[0].min_face_length == pytest.approx(3.3333 * 0.3048 + 0.2, abs=1e-3)
        assert len(result.storeys[0].faces) >= 2 and len(result.storeys[0].columns) == 1
    elif name == "House_Renga":
        assert scale == 0.001
        level1 = result.storeys[0]
        assert level1.storey.elevation == pytest.approx(-0.6)
        assert level1.floor == pytest.approx(0.6) and level1.cut_height == pytest.approx(0.9)
        assert len(level1.columns) == 5
    elif name == "ISSUE_021_Mini_Project":
        assert result.summary["features"]["wall_face"] == 0 and result.summary["features"]["column"] >= 20
    elif name == "UNTERAEGERI-A1":
        assert result.summary["elements"].get("IfcWall", 0) == 53  # IFC4 plain IfcWall
        assert result.summary["features"]["wall_face"] > 100
    else:
        pytest.skip("no unit trap in this model")
