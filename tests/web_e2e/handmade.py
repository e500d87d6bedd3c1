"""A hand-written map graph (ARCHITECTURE.md's schema) plus a little ifcOWL, for the browser tests
when no ingested model is at hand: a grid of rooms, walls with two faces each, corners, a column,
a glass wall and one IFC4 property set per wall in IFCtoRDF's form."""

from __future__ import annotations

from dataclasses import dataclass

from bimloc import ontology as O

MODEL = "handmade"


@dataclass(frozen=True)
class Wall:
    step: int
    name: str
    gid: str
    x0: float
    y0: float
    x1: float
    y1: float
    glass: bool = False


def _gid(n: int) -> str:
    alphabet = "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz_$"
    out = ""
    for _ in range(22):
        out += alphabet[n % 64]
        n = n // 64 + 7 * len(out)
    return out


def walls(rooms: int = 2) -> list[Wall]:
    """An ``rooms`` x ``rooms`` grid of 5 m rooms: horizontal and vertical wall axes."""
    out: list[Wall] = []
    step = 100
    size = 5.0 * rooms
    for i in range(rooms + 1):
        for j in range(rooms):
            for horizontal in (True, False):
                a, b = i * 5.0, j * 5.0
                x0, y0, x1, y1 = (b, a, b + 5.0, a) if horizontal else (a, b, a, b + 5.0)
                glass = not horizontal and a == size and j == 0
                out.append(Wall(step, f"Basic Wall:W{step}", _gid(step), x0, y0, x1, y1, glass))
                step += 1
    return out


def turtle(rooms: int = 2) -> str:
    """Turtle for the map graph and the ifcOWL graph (as TriG), one storey "Level 0"."""
    base = O.model_base(MODEL)
    storey = f"{base}IfcBuildingStorey_10"
    crs = O.storey_crs(MODEL, 10)
    ifc = O.IFC4
    m: list[str] = [
        f"<{base}IfcBuilding_5> a bot:Building ; bot:hasStorey <{storey}> .",
        f'<{storey}> a bot:Storey ; rdfs:label "Level 0" ; blc:crs <{crs}> ; blc:elevation 0.0 ; blc:minFaceLength 0.9 .',
    ]
    g: list[str] = [f"<{storey}> a ifc:IfcBuildingStorey ."]
    corners: dict[tuple[float, float], list[str]] = {}
    t = 0.1  # half thickness
    for w in walls(rooms):
        el = f"{base}IfcWall_{w.step}"
        m.append(
            f'<{storey}> bot:containsElement <{el}> . <{el}> a bot:Element ; blc:globalId "{w.gid}" ; '
            f'blc:ifcClass "IfcWall" ; rdfs:label "{w.name}" ; blc:isGlass {str(w.glass).lower()} .'
        )
        dx, dy = (0.0, t) if w.y0 == w.y1 else (t, 0.0)
        for side, sgn in (("a", 1), ("b", -1)):
            f = f"{el}/face/{side}"
            line = f"LINESTRING ({w.x0 + sgn * dx} {w.y0 + sgn * dy}, {w.x1 + sgn * dx} {w.y1 + sgn * dy})"
            m.append(_feature(f, "WallFaceFeature", [el], storey, crs, line))
        for p in ((w.x0, w.y0), (w.x1, w.y1)):
            corners.setdefault(p, []).append(el)
        # One property set per wall, as IFCtoRDF writes it (IFC4 names).
        rel, pset, prop = (
            f"{base}{k}_{w.step + 10_000 * i}"
            for i, k in enumerate(
                ("IfcRelDefinesByProperties", "IfcPropertySet", "IfcPropertySingleValue"), start=1
            )
        )
        g.append(
            f'<{el}> a ifc:IfcWall ; ifc:globalId_IfcRoot [ express:hasString "{w.gid}" ] .\n'
            f"<{rel}> a ifc:IfcRelDefinesByProperties ; ifc:relatedObjects_IfcRelDefinesByProperties <{el}> ;"
            f" ifc:relatingPropertyDefinition_IfcRelDefinesByProperties <{pset}> .\n"
            f'<{pset}> a ifc:IfcPropertySet ; ifc:name_IfcRoot [ a ifc:IfcLabel ; express:hasString "Pset_WallCommon" ] ;'
            f" ifc:hasProperties_IfcPropertySet <{prop}> .\n"
            f'<{prop}> a ifc:IfcPropertySingleValue ; ifc:name_IfcProperty [ a ifc:IfcIdentifier ; express:hasString "IsExternal" ] ;'
            f" ifc:nominalValue_IfcPropertySingleValue [ a ifc:IfcBoolean ; express:hasBoolean {'true' if w.x0 == 0 else 'false'} ] ."
        )
    for k, ((x, y), els) in enumerate(sorted(corners.items())):
        m.append(_feature(f"{base}corner/{k}", "CornerFeature", els, storey, crs, f"POINT ({x} {y})"))
    col = f"{base}IfcColumn_90"
    m.append(
        f'<{storey}> bot:containsElement <{col}> . <{col}> a bot:Element ; blc:globalId "{_gid(90)}" ; '
        f'blc:ifcClass "IfcColumn" ; rdfs:label "Column C1" ; blc:isGlass false .'
    )
    m.append(
        _feature(
            f"{col}/footprint",
            "ColumnFeature",
            [col],
            storey,
            crs,
            "POLYGON ((2.3 2.3, 2.7 2.3, 2.7 2.7, 2.3 2.7, 2.3 2.3))",
        )
    )
    prefixes = (
        "".join(f"@prefix {p}: <{ns}> .\n" for p, ns in O.PREFIXES.items()) + f"@prefix ifc: <{ifc}> .\n"
    )
    return (
        prefixes
        + f"<{O.map_graph(MODEL)}> {{\n"
        + "\n".join(m)
        + "\n}\n"
        + f"<{O.ifcowl_graph(MODEL)}> {{\n"
        + "\n".join(g)
        + "\n}\n"
    )


def _feature(f: str, kind: str, els: list[str], storey: str, crs: str, geometry: str) -> str:
    rep = " , ".join(f"<{e}>" for e in els)
    backs = " ".join(f"<{e}> blc:represented_by <{f}> ." for e in els)
    return (
        f"<{f}> a blc:ObjectFeatureRepresentation , blc:{kind} , geo:Feature ; blc:represents {rep} ;"
        f" blc:inStorey <{storey}> ; blc:perceivable_by blc:lidar2d ; geo:hasGeometry <{f}/geom> ;"
        f" geo:hasDefaultGeometry <{f}/geom> .\n<{f}/geom> a geo:Geometry ;"
        f' geo:asWKT "<{crs}> {geometry}"^^geo:wktLiteral .\n{backs}'
    )
