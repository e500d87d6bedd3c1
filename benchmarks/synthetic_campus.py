"""A synthetic campus robot map (ARCHITECTURE.md's map schema) for benchmarks: buildings of
storeys, each a grid of 5 m rooms with wall faces on the grid lines, corners at the crossings
and a column in every fourth room; one feature in ten is switched off for the LiDAR."""

from __future__ import annotations

import math
from dataclasses import dataclass

from bimloc import ontology

GRID = 27  # cells per side: 2,478 features per storey
CELL = 5.0


@dataclass(frozen=True, slots=True)
class Campus:
    ntriples: dict[str, bytes]  # map graph IRI -> N-Triples
    storeys: list[str]  # storey IRIs
    extent: float  # storeys span [0, extent] in x and y
    features: int


def _lines(model: str, storey_no: int) -> tuple[list[str], str, int]:
    base = ontology.model_base(model)
    storey = f"{base}IfcBuildingStorey_{storey_no}"
    crs = ontology.storey_crs(model, storey_no)
    a = f"<{ontology.RDF}type>"
    out = [
        f"<{storey}> {a} <{ontology.BOT}Storey> .",
        f'<{storey}> <{ontology.RDFS}label> "Level {storey_no}" .',
        f"<{storey}> <{ontology.STOREY_CRS}> <{crs}> .",
        f'<{storey}> <{ontology.BLC}elevation> "{3.0 * storey_no}"^^<{ontology.XSD}double> .',
    ]
    n = 0

    def feature(kind: str, wkt: str, cls: str) -> None:
        nonlocal n
        n += 1
        el = f"{base}{cls}_{storey_no * 100000 + n}"
        f = f"{base}feature/{storey_no}/{n}"
        g = f"{f}/geom"
        on = "perceivable_by" if n % 10 else "disabled_for"
        out.extend(
            [
                f"<{el}> {a} <{ontology.BOT}Element> .",
                f'<{el}> <{ontology.GLOBAL_ID}> "G{storey_no:03d}{n:06d}" .',
                f'<{el}> <{ontology.IFC_CLASS}> "{cls}" .',
                f'<{el}> <{ontology.IS_GLASS}> "false"^^<{ontology.XSD}boolean> .',
                f"<{el}> <{ontology.REPRESENTED_BY}> <{f}> .",
                f"<{storey}> <{ontology.BOT}containsElement> <{el}> .",
                f"<{f}> {a} <{ontology.OBJECT_FEATURE_REPRESENTATION}> .",
                f"<{f}> {a} <{ontology.FEATURE_KINDS[kind]}> .",
                f"<{f}> {a} <{ontology.GEO}Feature> .",
                f"<{f}> <{ontology.REPRESENTS}> <{el}> .",
                f"<{f}> <{ontology.IN_STOREY}> <{storey}> .",
                f"<{f}> <{ontology.BLC}{on}> <{ontology.LIDAR2D}> .",
                f"<{f}> <{ontology.HAS_GEOMETRY}> <{g}> .",
                f"<{f}> <{ontology.GEO}hasDefaultGeometry> <{g}> .",
                f"<{g}> {a} <{ontology.GEO}Geometry> .",
                f'<{g}> <{ontology.AS_WKT}> "<{crs}> {wkt}"^^<{ontology.WKT_LITERAL}> .',
            ]
        )

    for i in range(GRID + 1):
        for j in range(GRID):
            x, y = i * CELL, j * CELL
            feature("wall_face", f"LINESTRING ({x} {y}, {x} {y + CELL})", "IfcWall")
            feature("wall_face", f"LINESTRING ({y} {x}, {y + CELL} {x})", "IfcWall")
    for i in range(GRID + 1):
        for j in range(GRID + 1):
            feature("corner", f"POINT ({i * CELL} {j * CELL})", "IfcWall")
    for i in range(0, GRID, 2):
        for j in range(0, GRID, 2):
            cx, cy = i * CELL + 2.5, j * CELL + 2.5
            feature(
                "column",
                f"POLYGON (({cx - 0.2} {cy - 0.2}, {cx + 0.2} {cy - 0.2}, {cx + 0.2} {cy + 0.2}, "
                f"{cx - 0.2} {cy + 0.2}, {cx - 0.2} {cy - 0.2}))",
                "IfcColumn",
            )
    return out, storey, n


def campus(features: int = 100_000, storeys_per_building: int = 5) -> Campus:
    """About ``features`` map features over as many storeys as that takes."""
    per = 2 * (GRID + 1) * GRID + (GRID + 1) ** 2 + math.ceil(GRID / 2) ** 2
    n_storeys = max(1, math.ceil(features / per))
    graphs: dict[str, list[str]] = {}
    storeys: list[str] = []
    total = 0
    for k in range(n_storeys):
        model = f"campus-b{k // storeys_per_building:02d}"
        lines, storey, n = _lines(model, k)
        graphs.setdefault(ontology.map_graph(model), []).extend(lines)
        storeys.append(storey)
        total += n
    data = {g: ("\n".join(ls) + "\n").encode() for g, ls in graphs.items()}
    return Campus(data, storeys, GRID * CELL, total)
