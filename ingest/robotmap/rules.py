"""Perception rules read from Turtle (``ontology/rules.ttl`` or a user's file): which IFC classes
become which feature kinds, perceivable by which sensors, plus the map settings. Keeping this as
data lets a user say "our glass partitions are IfcWall, the LiDAR cannot see them" without code.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from bimloc import ontology
from bimloc.core.errors import BimlocError


@dataclass(frozen=True)
class Rule:
    """What one IFC class becomes: its feature kinds, the sensor types that perceive it, and
    whether its elements are glass (``blc:isGlass``: a 2D LiDAR sees through them)."""

    ifc_class: str
    kinds: frozenset[str]  # feature class IRIs (ontology.WALL_FACE, ontology.CORNER, ontology.COLUMN)
    perceived_by: tuple[str, ...]  # sensor type IRIs
    glass: bool = False


@dataclass(frozen=True)
class Rules:
    """The perception rules by IFC class name, plus the map settings: the sensor type, its mounting
    height above the storey floor (m, where the section is cut), the margin added to the widest
    door for the shortest face worth mapping (m), and that length when a storey has no door (m)."""

    rules: dict[str, Rule]  # by IFC class name
    sensor: str = ontology.LIDAR2D
    mounting_height: float = 0.3
    door_margin: float = 0.2
    default_min_face_length: float = 1.2
    source: str = ""

    def for_entity(self, entity: object) -> Rule | None:
        """The most specific rule whose class is ``entity``'s class or one of its supertypes."""
        import ifcopenshell.ifcopenshell_wrapper as w

        schema, name = entity.is_a(True).split(".")
        decl = w.schema_by_name(schema).declaration_by_name(name)
        while decl is not None:
            rule = self.rules.get(decl.name())
            if rule is not None:
                return rule
            decl = decl.supertype()
        return None

    def classes(self) -> list[str]:
        return sorted(self.rules)


def _float(graph: object, subject: object, predicate: str, default: float, source: Path) -> float:
    from rdflib import URIRef

    value = graph.value(subject, URIRef(predicate))
    if value is None:
        return default
    try:
        return float(value)
    except ValueError:
        raise BimlocError(f"{predicate} must be a number, got {value!r}", source) from None


def load_rules(path: str | Path | None = None) -> Rules:
    """Rules from ``path`` (Turtle), or the shipped ``rules.ttl``."""
    from rdflib import RDF, Graph, URIRef

    p = Path(path) if path is not None else ontology.data_file("rules.ttl")
    g = Graph()
    try:
        g.parse(p, format="turtle")
    except FileNotFoundError:
        raise BimlocError("rules file not found", p) from None
    except Exception as exc:  # rdflib raises assorted parser errors
        raise BimlocError(f"rules file is not valid Turtle: {exc}", p) from None
    rules: dict[str, Rule] = {}
    for node in g.subjects(RDF.type, URIRef(ontology.PERCEPTION_RULE)):
        cls = g.value(node, URIRef(ontology.APPLIES_TO_CLASS))
        if cls is None:
            raise BimlocError(f"perception rule {node} has no blc:appliesToClass", p)
        kinds = frozenset(str(k) for k in g.objects(node, URIRef(ontology.FEATURE_KIND)))
        unknown = kinds - set(ontology.FEATURE_KINDS.values())
        if unknown:
            raise BimlocError(f"rule for {cls}: unknown feature kind(s) {', '.join(sorted(unknown))}", p)
        glass = g.value(node, URIRef(ontology.GLASS_RULE))
        rules[str(cls)] = Rule(
            ifc_class=str(cls),
            kinds=kinds,
            perceived_by=tuple(sorted(str(s) for s in g.objects(node, URIRef(ontology.PERCEIVED_BY)))),
            glass=bool(glass.toPython()) if glass is not None else False,
        )
    if not rules:
        raise BimlocError("no blc:PerceptionRule in the rules file", p)
    settings = next(iter(g.subjects(RDF.type, URIRef(ontology.BLC + "MapSettings"))), None)
    if settings is None:
        return Rules(rules=rules, source=str(p))
    sensor = g.value(settings, URIRef(ontology.BLC + "sensor"))
    return Rules(
        rules=rules,
        sensor=str(sensor) if sensor is not None else ontology.LIDAR2D,
        mounting_height=_float(g, settings, ontology.MOUNTING_HEIGHT, 0.3, p),
        door_margin=_float(g, settings, ontology.DOOR_MARGIN, 0.2, p),
        default_min_face_length=_float(g, settings, ontology.DEFAULT_MIN_FACE_LENGTH, 1.2, p),
        source=str(p),
    )
