"""The robot map as RDF triples, in the schema of ARCHITECTURE.md ("The robot map graph")."""

from __future__ import annotations

from dataclasses import dataclass, field

import pyoxigraph as ox
import shapely

from bimloc import ontology as O

_TYPE = ox.NamedNode(O.RDF + "type")
_LABEL = ox.NamedNode(O.RDFS + "label")
_COMMENT = ox.NamedNode(O.RDFS + "comment")
_DOUBLE = ox.NamedNode(O.XSD + "double")
_BOOLEAN = ox.NamedNode(O.XSD + "boolean")
_WKT = ox.NamedNode(O.WKT_LITERAL)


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
        self.a(iri, O.OBJECT_FEATURE_REPRESENTATION, kind, O.GEO + "Feature")
        for el in elements:
            self.add(iri, O.REPRESENTS, el)
            self.add(el, O.REPRESENTED_BY, iri)
        self.add(iri, O.IN_STOREY, storey)
        for s in sensors:
            self.add(iri, O.PERCEIVABLE_BY, s)
        g = f"{iri}/geom"
        self.add(iri, O.HAS_GEOMETRY, g)
        self.add(iri, O.GEO + "hasDefaultGeometry", g)
        self.a(g, O.GEO + "Geometry")
        self.items.append(ox.Triple(nn(g), nn(O.AS_WKT), ox.Literal(O.wkt(crs, wkt_of(geom)), datatype=_WKT)))

    def ntriples(self) -> bytes:
        return ox.serialize(self.items, format=ox.RdfFormat.N_TRIPLES) or b""
