"""IFC -> the robot's 2D semantic map (GeoSPARQL features in each storey's frame).

``build_map`` is pure: it reads an opened ifcopenshell file and returns N-Triples for the map's
named graph plus a summary; the ingest command stores them.
"""

from __future__ import annotations

import time
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass

from bimloc.ingest.robotmap.config import MapConfig
from bimloc.ingest.robotmap.elements import Element, connections, select
from bimloc.ingest.robotmap.emit import Triples, emit_map_transform, emit_spaces, emit_storey
from bimloc.ingest.robotmap.frames import make_storey
from bimloc.ingest.robotmap.georef import map_conversion
from bimloc.ingest.robotmap.mesh import mesh_products
from bimloc.ingest.robotmap.openings import door_widths, min_face_lengths
from bimloc.ingest.robotmap.rules import load_rules
from bimloc.ingest.robotmap.storeymap import Column, StoreyMap, storey_map

__all__ = ["Column", "MapConfig", "MapResult", "StoreyMap", "build_map"]


@dataclass
class MapResult:
    """A model's robot map: N-Triples for ``map_graph(model_id)``, a summary (counts per IFC
    class, feature kind and storey, and timings) and the storeys' maps as shapely (for tests and
    callers in memory)."""

    ntriples: bytes
    summary: dict
    storeys: list[StoreyMap]


def build_map(
    ifc_file: object,
    model_id: str,
    rules_path: str | None = None,
    config: MapConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> MapResult:
    """The robot map of an opened IFC model: N-Triples for ``map_graph(model_id)`` and a summary.

    ``progress(done, total)`` is called while meshing, the slow part (seconds on large models)."""
    import ifcopenshell.util.unit

    t0 = time.perf_counter()
    cfg = config or MapConfig()
    rules = load_rules(rules_path)
    scale = float(ifcopenshell.util.unit.calculate_unit_scale(ifc_file))
    elements = select(ifc_file, rules, scale)
    meshes = mesh_products(ifc_file, [s for e in elements for s in e.sources], cfg.threads, progress)
    t_mesh = time.perf_counter() - t0
    per_storey, model_min = min_face_lengths(door_widths(ifc_file, scale), rules)
    groups: dict[int, list[Element]] = defaultdict(list)
    for el in elements:
        groups[el.container.id()].append(el)
    for s in ifc_file.by_type("IfcBuildingStorey"):
        groups.setdefault(s.id(), [])  # storeys without mapped elements still get a frame
    conns = connections(ifc_file, {e.entity.id(): "" for e in elements})
    storeys = []
    for cid in sorted(groups):
        storey = make_storey(model_id, ifc_file.by_id(cid), scale)
        storeys.append(
            storey_map(
                storey,
                groups[cid],
                meshes,
                model_id,
                rules,
                cfg,
                per_storey.get(cid, model_min),
                scale,
                conns,
            )
        )
    t = Triples()
    georef = map_conversion(ifc_file, model_id, scale)
    for sm in storeys:
        emit_storey(t, sm)
        if georef is not None:
            emit_map_transform(t, sm.storey.crs, georef.for_storey(sm.storey))
    mapped = {e.entity.id(): iri for sm in storeys for e, iri in zip(sm.elements, sm.iris, strict=True)}
    n_spaces = emit_spaces(
        t, ifc_file, model_id, mapped, {sm.storey.step_id: sm.storey.iri for sm in storeys}
    )
    data = t.ntriples()
    summary = _summary(storeys, conns, len(t.items), n_spaces, t_mesh, time.perf_counter() - t0)
    summary["georeferenced"] = None if georef is None else {"crs": georef.crs_name, "source": georef.source}
    return MapResult(data, summary, storeys)


def _summary(
    storeys: list[StoreyMap],
    conns: list[tuple[int, int, str]],
    triples: int,
    spaces: int,
    t_mesh: float,
    total: float,
) -> dict:
    kinds: Counter[str] = Counter()
    classes: Counter[str] = Counter()
    realised: set[str] = set()
    unconnected = 0
    for sm in storeys:
        kinds["wall_face"] += len(sm.faces)
        kinds["corner"] += len(sm.corners)
        kinds["column"] += len(sm.columns)
        classes.update(e.entity.is_a() for e in sm.elements)
        for c in sm.corners:
            realised.update(c.connections)
            unconnected += not c.connections
    return {
        "elements": dict(sorted(classes.items())),
        "features": dict(kinds),
        "storeys": [
            {
                "iri": sm.storey.iri,
                "label": sm.storey.label,
                "synthetic": sm.storey.synthetic_for is not None,
                "elevation": round(sm.storey.elevation, 4),
                "min_face_length": round(sm.min_face_length, 4),
                "cut_height": round(sm.cut_height, 4),
                "elements": len(sm.elements),
                "not_at_cut_height": len(sm.uncut),
                "without_geometry": len(sm.unmeshed),
            }
            for sm in storeys
        ],
        "connections": {
            "ifc": len(conns),
            "realised_by_corners": len(realised),
            "corners_without_ifc_connection": unconnected,
        },
        "spaces": spaces,
        "columns_from_profile": sum(c.source == "profile" for sm in storeys for c in sm.columns),
        "triples": triples,
        "seconds": round(total, 3),
        "seconds_meshing": round(t_mesh, 3),
    }
