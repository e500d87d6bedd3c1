"""Storey frames: each storey's ObjectPlacement with the whole placement chain resolved, in
metres, and which storey every element belongs to.

Models without storeys (elements contained directly in IfcSite or IfcBuilding) get a synthetic
storey for that container, in the container's frame, so every element lands in some frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bimloc import ontology


@dataclass(frozen=True)
class Storey:
    """One map frame. ``matrix`` maps storey coordinates to world coordinates (metres)."""

    iri: str
    step_id: int
    label: str
    crs: str
    matrix: np.ndarray
    parent: str | None  # IRI of the building (or the site/building holding a synthetic storey)
    synthetic_for: str | None = None  # IRI of the non-storey container this storey stands in for

    @property
    def world_to_frame(self) -> np.ndarray:
        """4x4 world -> storey frame (metres)."""
        return np.linalg.inv(self.matrix)

    @property
    def elevation(self) -> float:
        """The storey frame's height in the world (m)."""
        return float(self.matrix[2, 3])


def element_iri(model_id: str, entity: object) -> str:
    """The ifcOWL instance IRI (IFCtoRDF's naming), so the map links into the ifcOWL graph."""
    return f"{ontology.model_base(model_id)}{entity.is_a()}_{entity.id()}"


def placement_matrix(entity: object, unit_scale: float) -> np.ndarray:
    """Absolute 4x4 placement of a product in metres (identity if it has none)."""
    import ifcopenshell.util.placement

    placement = getattr(entity, "ObjectPlacement", None)
    if placement is None:
        return np.eye(4)
    m = np.array(ifcopenshell.util.placement.get_local_placement(placement), dtype=float)
    m[:3, 3] *= unit_scale
    return m


def spatial_parent(entity: object) -> object | None:
    """The spatial element directly holding ``entity`` (containment, aggregation or, for parts
    of an element such as curtain-wall plates, the whole's container)."""
    for rel in getattr(entity, "ContainedInStructure", None) or ():
        return rel.RelatingStructure
    for rel in getattr(entity, "Decomposes", None) or ():
        return rel.RelatingObject
    for rel in getattr(entity, "VoidsElements", None) or ():
        return rel.RelatingBuildingElement
    return None


def storey_of(entity: object) -> object | None:
    """The first IfcBuildingStorey above ``entity``, else its outermost-found spatial container
    (the one a synthetic storey is made for), else None."""
    seen: set[int] = set()
    node = spatial_parent(entity)
    fallback = None
    while node is not None and node.id() not in seen:
        seen.add(node.id())
        if node.is_a("IfcBuildingStorey"):
            return node
        if fallback is None and node.is_a("IfcSpatialStructureElement"):
            fallback = node
        node = spatial_parent(node)
    return fallback


def _building_of(storey: object) -> object | None:
    node = spatial_parent(storey)
    while node is not None:
        if node.is_a("IfcBuilding"):
            return node
        node = spatial_parent(node)
    return None


def make_storey(model_id: str, container: object, unit_scale: float) -> Storey:
    """The map frame for ``container``: the storey itself, or a synthetic one standing in for a
    site, building or space holding elements outside any storey."""
    matrix = placement_matrix(container, unit_scale)
    name = getattr(container, "Name", None) or ""
    if container.is_a("IfcBuildingStorey"):
        building = _building_of(container)
        return Storey(
            iri=element_iri(model_id, container),
            step_id=container.id(),
            label=name or f"storey #{container.id()}",
            crs=ontology.storey_crs(model_id, container.id()),
            matrix=matrix,
            parent=element_iri(model_id, building) if building is not None else None,
        )
    return Storey(
        iri=f"{ontology.model_base(model_id)}SyntheticStorey_{container.id()}",
        step_id=container.id(),
        label=f"{container.is_a()} {name}".strip() + " (no storey)",
        crs=ontology.storey_crs(model_id, container.id()),
        matrix=matrix,
        parent=element_iri(model_id, container),
        synthetic_for=element_iri(model_id, container),
    )
