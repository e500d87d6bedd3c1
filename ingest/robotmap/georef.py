"""A model's georeferencing: its map conversion, read once, composed per storey frame.

IFC4 and later state it as an ``IfcMapConversion`` from the model's representation context to an
``IfcProjectedCRS``; IFC2X3 has no such entity, and the buildingSMART georeferencing guide's
convention is a pair of property sets, ``ePSet_MapConversion`` and ``ePSet_ProjectedCRS``, on
the IfcProject (some tools put them on the IfcSite; both are read). Eastings, Northings and
OrthogonalHeight are in map units; Scale converts the model's length unit to map units. A
conversion without Scale is taken as a plain unit change from metres to the map unit (a
millimetre model with a metre map is then not stretched a thousandfold).
"""

from __future__ import annotations

from dataclasses import dataclass

from bimloc import ontology
from bimloc.ingest.robotmap.frames import Storey, element_iri
from bimloc.query.georef import MapTransform, epsg_code


@dataclass(frozen=True)
class MapConversion:
    """The model's conversion from world metres to the map CRS."""

    eastings: float  # map units
    northings: float
    height: float
    x_axis: tuple[float, float]  # the model's x axis in the map (abscissa, ordinate)
    scale: float  # map units per world metre
    crs_name: str
    source: str  # "IfcMapConversion" | "ePSet_MapConversion"
    entity: str  # ifcOWL IRI of the IfcMapConversion or the property set

    def for_storey(self, storey: Storey) -> MapTransform:
        """The map transform of ``storey``'s frame: the model's map conversion composed with the
        storey's placement."""
        code = epsg_code(self.crs_name)
        return MapTransform.compose(
            storey.matrix,
            self.eastings,
            self.northings,
            self.height,
            self.x_axis,
            self.scale,
            crs_name=self.crs_name,
            target_crs=ontology.epsg_crs(code) if code is not None else None,
            source=self.source,
            derived_from=self.entity,
        )


def _unit_metres(unit: object | None) -> float:
    """Metres per map unit of an IfcNamedUnit (1 when absent: EPSG projected CRSs are mostly
    in metres, and the CRS itself defines its unit)."""
    if unit is None:
        return 1.0
    import ifcopenshell.util.unit

    if unit.is_a("IfcSIUnit"):
        return float(ifcopenshell.util.unit.get_prefix_multiplier(unit.Prefix)) if unit.Prefix else 1.0
    if unit.is_a("IfcConversionBasedUnit"):
        factor = unit.ConversionFactor
        value = factor.ValueComponent.wrappedValue
        return float(value) * _unit_metres(factor.UnitComponent)
    return 1.0


def _scale(stated: float | None, unit_scale: float, map_unit_m: float) -> float:
    """Map units per world metre: Scale (map units per model unit) over the model unit in
    metres, or a plain unit change when Scale is not stated."""
    if stated:
        return float(stated) / unit_scale
    return 1.0 / map_unit_m


def _x_axis(abscissa: float | None, ordinate: float | None) -> tuple[float, float]:
    a, b = float(abscissa or 0.0), float(ordinate or 0.0)
    return (a, b) if (a or b) else (1.0, 0.0)


def _from_entity(ifc_file: object, model_id: str, unit_scale: float) -> MapConversion | None:
    for op in ifc_file.by_type("IfcMapConversion"):
        target = op.TargetCRS
        if target is None or not target.is_a("IfcProjectedCRS"):
            continue
        map_m = _unit_metres(getattr(target, "MapUnit", None))
        factor = getattr(op, "FactorX", None) or 1.0  # IfcMapConversionScaled (IFC4X3)
        return MapConversion(
            eastings=float(op.Eastings or 0.0),
            northings=float(op.Northings or 0.0),
            height=float(op.OrthogonalHeight or 0.0),
            x_axis=_x_axis(op.XAxisAbscissa, op.XAxisOrdinate),
            scale=_scale(op.Scale, unit_scale, map_m) * float(factor),
            crs_name=str(target.Name),
            source="IfcMapConversion",
            entity=element_iri(model_id, op),
        )
    return None


def _from_psets(ifc_file: object, model_id: str, unit_scale: float) -> MapConversion | None:
    import ifcopenshell.util.element

    for holder in [*ifc_file.by_type("IfcProject"), *ifc_file.by_type("IfcSite")]:
        psets = ifcopenshell.util.element.get_psets(holder)
        conv = psets.get("ePSet_MapConversion")
        crs = psets.get("ePSet_ProjectedCRS") or {}
        if not conv:
            continue
        return MapConversion(
            eastings=float(conv.get("Eastings") or 0.0),
            northings=float(conv.get("Northings") or 0.0),
            height=float(conv.get("OrthogonalHeight") or 0.0),
            x_axis=_x_axis(conv.get("XAxisAbscissa"), conv.get("XAxisOrdinate")),
            scale=_scale(conv.get("Scale"), unit_scale, 1.0),
            crs_name=str(crs.get("Name") or conv.get("TargetCRS") or "unnamed CRS"),
            source="ePSet_MapConversion",
            entity=element_iri(model_id, ifc_file.by_id(conv["id"])),
        )
    return None


def map_conversion(ifc_file: object, model_id: str, unit_scale: float) -> MapConversion | None:
    """The model's map conversion (the entity first, then the IFC2X3 property sets), or None."""
    if ifc_file.schema != "IFC2X3":
        found = _from_entity(ifc_file, model_id, unit_scale)
        if found is not None:
            return found
    return _from_psets(ifc_file, model_id, unit_scale)
