"""The ifcOWL shape of every EXPRESS declaration, derived from the schema ifcopenshell carries.

IFCtoRDF reads the EXPRESS schema to decide how each attribute becomes RDF; we do the same from
``ifcopenshell_wrapper.schema_by_name`` instead of hand-written tables, so IFC2X3, IFC4 and
IFC4X3_ADD2 all come from one set of rules:

- a property per explicit attribute, ``lowerCamel(name) + "_" + declaring entity``;
- an entity-typed value is a link to the instance;
- a defined type over a simple type (``IfcLabel``) is a value node of that class with an
  ``express:has<Primitive>`` literal; a bare simple type uses ``express:<PRIMITIVE>``;
- an ENUMERATION value is the individual ``ifc:<VALUE>``;
- a SELECT value is shaped by the type it carries (``IFCLABEL('x')`` -> an ``IfcLabel`` node);
- a LIST/ARRAY is a chain of ``<Element>_List`` nodes (``_List_List`` when nested); a defined
  type over an aggregate (``IfcCompoundPlaneAngleMeasure``) is a chain of its own class;
- a SET/BAG is the property repeated once per member.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

from bimloc.ontology import EXPRESS, IFCOWL_NS

# ifcopenshell's simple-type names -> (express class local name, value property, xsd datatype)
PRIMITIVES = {
    "string": ("STRING", "hasString", "string"),
    "real": ("REAL", "hasDouble", "double"),
    "number": ("NUMBER", "hasDouble", "double"),
    "integer": ("INTEGER", "hasInteger", "integer"),
    "boolean": ("BOOLEAN", "hasBoolean", "boolean"),
    "logical": ("LOGICAL", "hasLogical", None),  # object: express:TRUE|FALSE|UNKNOWN
    "binary": ("BINARY", "hasHexBinary", "hexBinary"),
}


@dataclass(frozen=True)
class Simple:
    """A value node: ``<node> a <cls> ; express:<prop> literal``."""

    cls: str  # class IRI
    local: str  # local name used for the node's IRI (base + local + "_" + n)
    primitive: str  # a key of PRIMITIVES


@dataclass(frozen=True)
class Enum:
    """An ENUMERATION value: the individual ``ns + VALUE``."""

    ns: str


@dataclass(frozen=True)
class EntityRef:
    """An entity-typed value: a link to the instance's node."""


@dataclass(frozen=True)
class Select:
    """Shape decided per value: an entity link, or the shape of the typed value's own type."""

    schema: str


@dataclass(frozen=True)
class Chain:
    """An ordered aggregate: a ``list:OWLList`` chain of ``cls`` nodes."""

    cls: str
    local: str
    element: Shape


@dataclass(frozen=True)
class Repeated:
    """An unordered aggregate (SET/BAG): the property once per member."""

    element: Shape


Shape = Simple | Enum | EntityRef | Select | Chain | Repeated


@dataclass(frozen=True)
class Attribute:
    """One explicit attribute of an entity and how its value becomes RDF."""

    index: int  # position in the STEP record
    name: str
    prop: str  # property IRI
    shape: Shape
    range: str  # the ifcOWL rdfs:range of ``prop`` (checked against the published ontologies)


@dataclass(frozen=True)
class EntityPlan:
    """How the STEP records of one entity become triples: its ifcOWL class and its attributes in
    record order (inherited ones included, those a subtype DERIVEs left out)."""

    name: str
    cls: str
    attributes: tuple[Attribute, ...] = field(default=())


def lower_camel(name: str) -> str:
    """IFCtoRDF's property stem: the attribute name with its first letter in lower case."""
    return name[:1].lower() + name[1:]


def ifcowl_namespace(schema: str) -> str:
    try:
        return IFCOWL_NS[schema.upper()]
    except KeyError:
        raise ValueError(f"no ifcOWL namespace for schema {schema}") from None


def _wrapper_schema(schema: str):  # -> ifcopenshell_wrapper.schema_definition
    import ifcopenshell.ifcopenshell_wrapper as ifcopenshell_wrapper

    return ifcopenshell_wrapper.schema_by_name(schema)


def _shape_of_type(t, schema: str, ns: str) -> Shape:
    """Shape of a parameter type (named_type / simple_type / aggregation_type)."""
    agg = t.as_aggregation_type()
    if agg is not None:
        element = _shape_of_type(agg.type_of_element(), schema, ns)
        if agg.type_of_aggregation_string() in ("set", "bag"):
            return Repeated(element)
        local = list_local_name(agg.type_of_element()) + "_List"
        return Chain(_class_iri(local, ns), local, element)
    named = t.as_named_type()
    if named is not None:
        return shape_of_declaration(named.declared_type().name(), schema)
    simple = t.as_simple_type()
    prim = simple.declared_type()
    local = PRIMITIVES[prim][0]
    return Simple(EXPRESS + local, local, prim)


def _class_iri(local: str, ns: str) -> str:
    # Lists of bare simple types live in the EXPRESS ontology (express:REAL_List ...).
    stem = local.split("_", 1)[0]
    return (EXPRESS if stem in {p[0] for p in PRIMITIVES.values()} else ns) + local


def range_iri(t, ns: str) -> str:
    """The class ifcOWL declares as the range of an attribute of type ``t``."""
    agg = t.as_aggregation_type()
    if agg is not None:
        if agg.type_of_aggregation_string() in ("set", "bag"):
            return range_iri(agg.type_of_element(), ns)
        return _class_iri(list_local_name(agg.type_of_element()) + "_List", ns)
    named = t.as_named_type()
    if named is not None:
        return ns + named.declared_type().name()
    return EXPRESS + PRIMITIVES[t.as_simple_type().declared_type()][0]


def list_local_name(t) -> str:
    """Name of the element type as used in ``<Name>_List`` (nested lists add ``_List``)."""
    agg = t.as_aggregation_type()
    if agg is not None:
        return list_local_name(agg.type_of_element()) + "_List"
    named = t.as_named_type()
    if named is not None:
        return named.declared_type().name()
    return PRIMITIVES[t.as_simple_type().declared_type()][0]


@cache
def shape_of_declaration(name: str, schema: str) -> Shape:
    """Shape of a value whose type is the named declaration (entity, type, enum, select)."""
    ns = ifcowl_namespace(schema)
    decl = _wrapper_schema(schema).declaration_by_name(name)
    if decl.as_entity() is not None:
        return EntityRef()
    if decl.as_enumeration_type() is not None:
        return Enum(ns)
    if decl.as_select_type() is not None:
        return Select(schema)
    underlying = decl.as_type_declaration().declared_type()
    inner = _shape_of_type(underlying, schema, ns)
    if isinstance(inner, Simple):
        return Simple(ns + decl.name(), decl.name(), inner.primitive)
    if isinstance(inner, Chain):  # a defined type over a LIST/ARRAY: its own class is the chain
        return Chain(ns + decl.name(), decl.name(), inner.element)
    return inner  # a defined type over another named type (select, enum, ...) or a SET


def declaring_entities(entity) -> list[tuple[object, str]]:
    """(attribute, declaring entity name) for every attribute, supertypes first (STEP order)."""
    chain = []
    e = entity
    while e is not None:
        chain.append(e)
        e = e.supertype()
    out = []
    for decl in reversed(chain):
        out.extend((a, decl.name()) for a in decl.attributes())
    return out


@cache
def entity_plan(name: str, schema: str) -> EntityPlan:
    """How one entity type's STEP record becomes triples; computed once per type and schema."""
    ns = ifcowl_namespace(schema)
    decl = _wrapper_schema(schema).declaration_by_name(name).as_entity()
    derived = decl.derived()  # attributes redeclared as DERIVE in a subtype: '*' in the file
    attrs = []
    for i, (a, owner) in enumerate(declaring_entities(decl)):
        if derived[i]:
            continue
        t = a.type_of_attribute()
        prop = ns + f"{lower_camel(a.name())}_{owner}"
        attrs.append(Attribute(i, a.name(), prop, _shape_of_type(t, schema, ns), range_iri(t, ns)))
    return EntityPlan(decl.name(), ns + decl.name(), tuple(attrs))
