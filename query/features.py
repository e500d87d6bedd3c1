"""The map as the robot and the simulator see it: typed features with shapely geometry.

This is the boundary between the graph and the layers above it. The localizer, the simulator
and the comparison never read RDF; they get :class:`MapFeature` objects from the functions of
this layer (``near``, ``storey_features``) and hand RDF back through the store.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from shapely.geometry.base import BaseGeometry

FeatureKind = Literal["wall_face", "corner", "column"]  # the keys of ontology.FEATURE_KINDS


class _WeakReferenceable:
    """A ``__weakref__`` slot, which ``dataclass(slots=True)`` leaves out (Python 3.10 has no
    ``weakref_slot``): caches of a feature's derived values can drop them with the feature."""

    __slots__ = ("__weakref__",)


@dataclass(frozen=True, slots=True)
class MapFeature(_WeakReferenceable):
    """One ObjectFeatureRepresentation of the robot map, in its storey's frame (metres)."""

    iri: str  # the ObjectFeatureRepresentation
    kind: FeatureKind
    geometry: BaseGeometry  # LineString (wall face), Point (corner), Polygon (column)
    element: str  # ifcOWL instance IRI of the IFC element (first one for a corner)
    global_id: str
    ifc_class: str
    perceivable: bool = True  # perceivable_by the requested sensor right now
    glass: bool = False
    elements: tuple[str, ...] = field(default=())  # all elements a corner joins


def to_json(f: MapFeature) -> dict:
    """A feature as a JSON object (geometry as WKT), the inverse of :func:`from_json`."""
    return {
        "feature": f.iri,
        "kind": f.kind,
        "wkt": f.geometry.wkt,
        "element": f.element,
        "elements": list(f.elements),
        "globalId": f.global_id,
        "ifcClass": f.ifc_class,
        "perceivable": f.perceivable,
        "glass": f.glass,
    }


def from_json(d: dict) -> MapFeature:
    import shapely

    return MapFeature(
        iri=str(d["feature"]),
        kind=d["kind"],
        geometry=shapely.from_wkt(str(d["wkt"])),
        element=str(d["element"]),
        global_id=str(d["globalId"]),
        ifc_class=str(d["ifcClass"]),
        perceivable=bool(d["perceivable"]),
        glass=bool(d["glass"]),
        elements=tuple(str(e) for e in d.get("elements") or ()),
    )
