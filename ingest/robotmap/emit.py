"""The robot map as RDF triples, in the schema of ARCHITECTURE.md ("The robot map graph")."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pyoxigraph as ox
import shapely

from bimloc import ontology
from bimloc.ingest.robotmap.frames import element_iri, spatial_parent
from bimloc.ingest.robotmap.storeymap import StoreyMap
from bimloc.query.georef import MapTransform

_TYPE = ox.NamedNode(ontology.RDF + "type")
_LABEL = ox.NamedNode(ontology.RDFS + "label")
_COMMENT = ox.NamedNode(ontology.RDFS + "comment")
_DOUBLE = ox.NamedNode(ontology.XSD + "double")
_BOOLEAN = ox.NamedNode(ontology.XSD + "boolean")
_WKT = ox.NamedNode(ontology.WKT_LITERAL)


def nn(iri: str) -> ox.NamedNode:
    return ox.NamedNode(iri)


def wkt_of(geom: shapely.Geometry) -> str:
    return shapely.to_wkt(geom, rounding_precision=5, trim=True)


@dataclass
class Triples:
    """Collects triples with a few helpers for the literal kinds the map uses."""

    items: list[ox.Triple] = field(default_factory=list)

    def add(self, s: str, p: str, o: str | ox.Literal | ox.NamedNode) -> None:
        obj = o if isinstance(o, ox.Literal | ox.NamedNode) else nn(o)
        self.items.append(ox.Triple(nn(s), nn(p), obj))

    def a(self, s: str, *classes: str) -> None:
        for c in classes:
            self.items.append(ox.Triple(nn(s), _TYPE, nn(c)))

    def text(self, s: str, p: str, value: str) -> None:
        self.items.append(ox.Triple(nn(s), nn(p), ox.Literal(value)))

    def label(self, s: str, value: str) -> None:
        self.items.append(ox.Triple(nn(s), _LABEL, ox.Literal(value)))

    def comment(self, s: str, value: str) -> None:
        self.items.append(ox.Triple(nn(s), _COMMENT, ox.Literal(value)))

    def double(self, s: str, p: str, value: float) -> None:
        self.items.append(ox.Triple(nn(s), nn(p), ox.Literal(repr(float(value)), datatype=_DOUBLE)))

    def boolean(self, s: str, p: str, value: bool) -> None:
        self.items.append(
            ox.Triple(nn(s), nn(p), ox.Literal("true" if value else "false", datatype=_BOOLEAN))
        )

    def feature(
        self,
        iri: str,
        kind: str,
        elements: list[str],
        storey: str,
        crs: str,
        geom: shapely.Geometry,
        sensors: tuple[str, ...],
    ) -> None:
        """One ObjectFeatureRepresentation with its geometry, linked both ways to its elements."""
        self.a(iri, ontology.OBJECT_FEATURE_REPRESENTATION, kind, ontology.GEO + "Feature")
        for el in elements:
            self.add(iri, ontology.REPRESENTS, el)
            self.add(el, ontology.REPRESENTED_BY, iri)
        self.add(iri, ontology.IN_STOREY, storey)
        for s in sensors:
            self.add(iri, ontology.PERCEIVABLE_BY, s)
        g = f"{iri}/geom"
        self.add(iri, ontology.HAS_GEOMETRY, g)
        self.add(iri, ontology.GEO + "hasDefaultGeometry", g)
        self.a(g, ontology.GEO + "Geometry")
        self.items.append(
            ox.Triple(nn(g), nn(ontology.AS_WKT), ox.Literal(ontology.wkt(crs, wkt_of(geom)), datatype=_WKT))
        )

    def ntriples(self) -> bytes:
        return ox.serialize(self.items, format=ox.RdfFormat.N_TRIPLES) or b""


def emit_map_transform(t: Triples, crs: str, mt: MapTransform) -> None:
    """The storey CRS's ``blc:MapTransform`` (ARCHITECTURE.md, "Georeferencing")."""
    node = ontology.map_transform_iri(crs)
    t.add(crs, ontology.MAP_TRANSFORM, node)
    t.a(node, ontology.MAP_TRANSFORM_CLASS, ontology.PROV + "Entity")
    for p, v in (
        (ontology.MAP_EASTING, mt.origin[0]),
        (ontology.MAP_NORTHING, mt.origin[1]),
        (ontology.MAP_HEIGHT, mt.origin[2]),
        (ontology.MAP_X_ABSCISSA, mt.x_axis[0]),
        (ontology.MAP_X_ORDINATE, mt.x_axis[1]),
        (ontology.MAP_SCALE, mt.scale),
    ):
        t.double(node, p, v)
    t.text(node, ontology.TARGET_CRS_NAME, mt.crs_name)
    if mt.target_crs is not None:
        t.add(node, ontology.TARGET_CRS, mt.target_crs)
    t.text(node, ontology.MAP_SOURCE, mt.source)
    t.add(node, ontology.PROV + "wasDerivedFrom", mt.derived_from)


def emit_storey(t: Triples, sm: StoreyMap) -> None:
    """The storey's own triples: its CRS, elevation, placement in the world (x, y m, yaw rad),
    cut height and shortest mapped face (m)."""
    st = sm.storey
    t.a(st.iri, ontology.BOT + "Storey")
    t.label(st.iri, st.label)
    t.add(st.iri, ontology.STOREY_CRS, st.crs)
    t.double(st.iri, ontology.ELEVATION, st.elevation)
    t.double(st.iri, ontology.WORLD_X, float(st.matrix[0, 3]))
    t.double(st.iri, ontology.WORLD_Y, float(st.matrix[1, 3]))
    t.double(st.iri, ontology.WORLD_YAW, math.atan2(st.matrix[1, 0], st.matrix[0, 0]))
    t.double(st.iri, ontology.CUT_HEIGHT, sm.cut_height)
    t.double(st.iri, ontology.MIN_FACE_LENGTH, sm.min_face_length)
    if st.synthetic_for is not None:
        t.add(st.iri, ontology.SYNTHETIC_FOR, st.synthetic_for)
        t.comment(
            st.iri,
            "Synthetic storey: the model has elements outside any IfcBuildingStorey; "
            "this is their container's frame.",
        )
    if st.parent is not None:
        t.add(st.parent, ontology.BOT + "hasStorey", st.iri)
    for iri, el in zip(sm.iris, sm.elements, strict=True):
        e = el.entity
        t.a(iri, ontology.BOT + "Element")
        t.text(iri, ontology.GLOBAL_ID, e.GlobalId)
        t.text(iri, ontology.IFC_CLASS, e.is_a())
        if getattr(e, "Name", None):
            t.label(iri, e.Name)
        t.boolean(iri, ontology.IS_GLASS, el.rule.glass)
        t.add(st.iri, ontology.BOT + "containsElement", iri)
    sensors = [el.rule.perceived_by for el in sm.elements]
    for k, c in enumerate(sm.corners):
        iri = sm.corner_iri(k)
        common = set.intersection(*(set(sensors[o]) for o in c.owners)) if not c.collinear else set()
        t.feature(
            iri,
            ontology.CORNER,
            [sm.iris[o] for o in c.owners],
            st.iri,
            st.crs,
            shapely.Point(c.point),
            tuple(sorted(common)),
        )
        t.boolean(iri, ontology.COLLINEAR, c.collinear)
        for rel in c.connections:
            t.add(iri, ontology.CONNECTED_BY, rel)
    for i, f in enumerate(sm.faces):
        iri = sm.face_iri(i)
        t.feature(
            iri,
            ontology.WALL_FACE,
            [sm.iris[f.owner]],
            st.iri,
            st.crs,
            shapely.LineString(f.coords),
            sensors[f.owner],
        )
        if f.start is not None:
            t.add(iri, ontology.START_CORNER, sm.corner_iri(f.start))
        if f.end is not None:
            t.add(iri, ontology.END_CORNER, sm.corner_iri(f.end))
    for col in sm.columns:
        iri = f"{sm.iris[col.element]}/footprint"
        t.feature(
            iri, ontology.COLUMN, [sm.iris[col.element]], st.iri, st.crs, col.polygon, sensors[col.element]
        )
        t.text(iri, ontology.FOOTPRINT_SOURCE, col.source)


def emit_spaces(
    t: Triples, ifc_file: object, model_id: str, mapped: dict[int, str], storeys: dict[int, str]
) -> int:
    """bot:Space links from IfcRelSpaceBoundary and from containment in spaces."""
    links: set[tuple[int, str, int]] = set()
    for rel in ifc_file.by_type("IfcRelSpaceBoundary"):
        space, el = rel.RelatingSpace, rel.RelatedBuildingElement
        if space is not None and el is not None and space.is_a("IfcSpace") and el.id() in mapped:
            links.add((space.id(), "adjacentElement", el.id()))
    for rel in ifc_file.by_type("IfcRelContainedInSpatialStructure"):
        space = rel.RelatingStructure
        if space.is_a("IfcSpace"):
            links.update(
                (space.id(), "containsElement", e.id()) for e in rel.RelatedElements if e.id() in mapped
            )
    spaces = {s for s, _, _ in links}
    for sid in sorted(spaces):
        space = ifc_file.by_id(sid)
        iri = element_iri(model_id, space)
        t.a(iri, ontology.BOT + "Space")
        if space.Name:
            t.label(iri, space.Name)
        parent = spatial_parent(space)
        if parent is not None and parent.id() in storeys:
            t.add(storeys[parent.id()], ontology.BOT + "hasSpace", iri)
    for sid, how, eid in sorted(links):
        space_iri = element_iri(model_id, ifc_file.by_id(sid))
        t.add(space_iri, ontology.BOT + how, mapped[eid])
        if how == "containsElement":
            t.add(mapped[eid], ontology.IN_SPACE, space_iri)
    return len(spaces)
