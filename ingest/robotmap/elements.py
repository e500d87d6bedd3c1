"""Reading the elements the rules select: their storey, placement, wall axis, and the model's
wall connections (IfcRelConnectsPathElements)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from bimloc.ingest.robotmap.frames import placement_matrix, storey_of
from bimloc.ingest.robotmap.rules import Rule, Rules


@dataclass(frozen=True)
class Element:
    """An IFC product to map: its perception rule, the storey it is mapped in, its placement and the
    products whose bodies make its geometry (itself, or its parts when it is decomposed)."""

    entity: object
    rule: Rule
    container: object  # the storey (or stand-in container) it is mapped in
    matrix: np.ndarray  # its placement, metres
    sources: tuple[object, ...]  # the products whose meshes make its body (itself, or its parts)


def _parts(entity: object) -> list[object]:
    import ifcopenshell.util.element

    return [
        p for p in ifcopenshell.util.element.get_decomposition(entity) if getattr(p, "Representation", None)
    ]


def select(ifc_file: object, rules: Rules, unit_scale: float) -> list[Element]:
    """Every element some rule applies to, in STEP id order (deterministic IRIs and output)."""
    project = next(iter(ifc_file.by_type("IfcProject")), None)
    seen: set[int] = set()
    out = []
    for cls in rules.classes():
        try:
            entities = ifc_file.by_type(cls)
        except RuntimeError:  # the class is not in this schema (e.g. IfcWallStandardCase in IFC4X3)
            continue
        for e in entities:
            if e.id() in seen:
                continue
            seen.add(e.id())
            rule = rules.for_entity(e)
            if rule is None or not rule.kinds:
                continue
            container = storey_of(e) or project
            if container is None:
                continue
            sources = (e,) if getattr(e, "Representation", None) else tuple(_parts(e))
            out.append(Element(e, rule, container, placement_matrix(e, unit_scale), sources))
    return sorted(out, key=lambda el: el.entity.id())


def axis_points(entity: object) -> np.ndarray | None:
    """(n, 2) points of the Axis representation in the element's own frame, file units, where
    it is an IfcPolyline or IfcIndexedPolyCurve (what the ten test models and Revit/ArchiCAD
    write); None otherwise."""
    rep = getattr(entity, "Representation", None)
    axes = [
        r for r in (rep.Representations if rep else ()) if r.RepresentationIdentifier == "Axis" and r.Items
    ]
    if not axes:
        return None
    curve = axes[0].Items[0]
    if curve.is_a("IfcPolyline"):
        pts = [p.Coordinates for p in curve.Points]
    elif curve.is_a("IfcIndexedPolyCurve"):
        pts = list(curve.Points.CoordList)
    else:
        return None
    return np.array([(p[0], p[1]) for p in pts], dtype=float) if len(pts) >= 2 else None


def axis_line(element: Element, world_to_frame: np.ndarray, unit_scale: float) -> shapely.LineString | None:
    """The wall's Axis in the storey frame (metres)."""
    pts = axis_points(element.entity)
    if pts is None:
        return None
    local = np.c_[pts * unit_scale, np.zeros(len(pts)), np.ones(len(pts))]
    framed = local @ (world_to_frame @ element.matrix).T
    line = shapely.LineString(framed[:, :2])
    return line if line.length > 0 else None


def connections(ifc_file: object, iri_of: dict[int, str]) -> list[tuple[int, int, str]]:
    """(relating STEP id, related STEP id, relationship step id) of path connections between
    mapped elements."""
    out = []
    for rel in ifc_file.by_type("IfcRelConnectsPathElements"):
        a, b = rel.RelatingElement, rel.RelatedElement
        if a is not None and b is not None and a.id() in iri_of and b.id() in iri_of:
            out.append((a.id(), b.id(), rel.id()))
    return out
