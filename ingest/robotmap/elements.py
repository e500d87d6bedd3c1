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


def axis_line(element: Element, world_to_frame: np.ndarray, unit_scale: float) -> shapely.LineString | None:
    """The wall's Axis representation (IfcPolyline or IfcIndexedPolyCurve) in the storey frame."""
    rep = getattr(element.entity, "Representation", None)
    if rep is None:
        return None
    for r in rep.Representations:
        if r.RepresentationIdentifier != "Axis" or not r.Items:
            continue
        curve = r.Items[0]
        if curve.is_a("IfcPolyline"):
            pts = [p.Coordinates for p in curve.Points]
        elif curve.is_a("IfcIndexedPolyCurve"):
            pts = list(curve.Points.CoordList)
        else:
            return None
        xy = np.array([(p[0], p[1]) for p in pts], dtype=float) * unit_scale
        if len(xy) < 2:
            return None
        local = np.c_[xy, np.zeros(len(xy)), np.ones(len(xy))]
        framed = local @ (world_to_frame @ element.matrix).T
        line = shapely.LineString(framed[:, :2])
        return line if line.length > 0 else None
    return None


def connections(ifc_file: object, iri_of: dict[int, str]) -> list[tuple[int, int, str]]:
    """(relating STEP id, related STEP id, relationship step id) of path connections between
    mapped elements."""
    out = []
    for rel in ifc_file.by_type("IfcRelConnectsPathElements"):
        a, b = rel.RelatingElement, rel.RelatedElement
        if a is not None and b is not None and a.id() in iri_of and b.id() in iri_of:
            out.append((a.id(), b.id(), rel.id()))
    return out
