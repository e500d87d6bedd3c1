"""IFC -> the robot's 2D semantic map (GeoSPARQL features in each storey's frame).

``build_map`` is pure: it reads an opened ifcopenshell file and returns N-Triples for the map's
named graph plus a summary; the ingest command stores them.
"""

from __future__ import annotations

import time
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import shapely

from bimloc import ontology as O
from bimloc.ingest.robotmap.columns import footprint, profile_footprint
from bimloc.ingest.robotmap.config import MapConfig
from bimloc.ingest.robotmap.corners import Corner, Face, faces_and_corners, link_connections
from bimloc.ingest.robotmap.elements import Element, axis_line, connections, select
from bimloc.ingest.robotmap.emit import Triples
from bimloc.ingest.robotmap.frames import Storey, element_iri, make_storey
from bimloc.ingest.robotmap.mesh import Mesh, mesh_products, section, z_range
from bimloc.ingest.robotmap.openings import door_widths, min_face_lengths
from bimloc.ingest.robotmap.rules import Rules, load_rules
from bimloc.ingest.robotmap.walls import Outline, visible_rings, wall_axis

__all__ = ["MapConfig", "MapResult", "StoreyMap", "build_map"]


@dataclass
class Column:
    element: int  # index into StoreyMap.elements
    polygon: shapely.Polygon
    source: str  # "profile" | "section"


@dataclass
class StoreyMap:
    """One storey's map before it becomes RDF (kept for tests and callers that want shapely)."""

    storey: Storey
    cut_height: float
    min_face_length: float
    elements: list[Element] = field(default_factory=list)
    iris: list[str] = field(default_factory=list)  # element IRIs, parallel to ``elements``
    outlines: list[Outline] = field(default_factory=list)  # Outline.index -> element index
    faces: list[Face] = field(default_factory=list)  # Face.owner is an element index
    corners: list[Corner] = field(default_factory=list)
    columns: list[Column] = field(default_factory=list)
    uncut: list[int] = field(default_factory=list)  # elements with no body at the cut height
    floor: float = 0.0  # floor above the storey frame (the cut is this + the sensor height)

    def face_iri(self, i: int) -> str:
        return f"{self.iris[self.faces[i].owner]}/face/{self._face_rank[i]}"

    def corner_iri(self, k: int) -> str:
        return f"{self.storey.iri}/corner/{k}"

    def __post_init__(self) -> None:
        self._face_rank: list[int] = []

    def rank_faces(self) -> None:
        """Number each element's faces 0, 1, ... in output order (stable IRIs)."""
        seen: Counter[int] = Counter()
        self._face_rank = []
        for f in self.faces:
            self._face_rank.append(seen[f.owner])
            seen[f.owner] += 1


@dataclass
class MapResult:
    ntriples: bytes
    summary: dict
    storeys: list[StoreyMap]


def _cut(el: Element, meshes: dict[int, Mesh], w2f: np.ndarray, z: float) -> shapely.MultiPolygon:
    parts = [section(meshes[s.id()], w2f, z) for s in el.sources if s.id() in meshes]
    parts = [p for p in parts if not p.is_empty]
    if not parts:
        return shapely.MultiPolygon()
    merged = shapely.union_all(parts)
    polys = [g for g in shapely.get_parts(merged) if isinstance(g, shapely.Polygon)]
    return shapely.MultiPolygon(polys)


def floor_offset(elements: list[Element], meshes: dict[int, Mesh], w2f: np.ndarray) -> float:
    """Height of the floor above the storey frame: the base most of the storey's walls and
    columns stand on, where that is above the frame (House_Renga's level 1 frame is 0.6 m below
    its floor slab); otherwise 0, the frame itself."""
    bases = [
        round(z_range(meshes[s.id()], w2f)[0], 2) for e in elements for s in e.sources[:1] if s.id() in meshes
    ]
    if not bases:
        return 0.0
    common = Counter(bases).most_common()
    best = max(n for _, n in common)
    base = min(z for z, n in common if n == best)  # ties: the lower floor
    return base if base > 0.02 else 0.0


def _storey_map(
    storey: Storey,
    elements: list[Element],
    meshes: dict[int, Mesh],
    model_id: str,
    rules: Rules,
    cfg: MapConfig,
    min_len: float,
    unit_scale: float,
    conns: list[tuple[int, int, str]],
) -> StoreyMap:
    w2f = storey.world_to_frame
    height = cfg.cut_height if cfg.cut_height is not None else rules.mounting_height
    floor = floor_offset(elements, meshes, w2f) if cfg.follow_floor else 0.0
    sm = StoreyMap(
        storey, floor + height, min_len, elements, [element_iri(model_id, e.entity) for e in elements]
    )
    sm.floor = floor
    for i, el in enumerate(elements):
        cut = _cut(el, meshes, w2f, sm.cut_height)
        if cut.is_empty:
            sm.uncut.append(i)
            continue
        if O.WALL_FACE in el.rule.kinds:
            axis = axis_line(el, w2f, unit_scale) or wall_axis(cut)
            sm.outlines.append(Outline(i, sm.iris[i], True, cut, axis))
        if O.COLUMN in el.rule.kinds:
            prof = profile_footprint(el.entity, el.matrix, w2f, unit_scale)
            poly, source = footprint(prof, cut)
            if poly is not None:
                sm.columns.append(Column(i, poly, source))
                sm.outlines.append(Outline(i, sm.iris[i], False, shapely.MultiPolygon([poly])))
    rings = visible_rings(sm.outlines, cfg.walls)
    corner_walls = {i for i, el in enumerate(elements) if O.CORNER in el.rule.kinds}
    sm.faces, sm.corners = faces_and_corners(rings, corner_walls, cfg.walls)
    index = {e.entity.id(): i for i, e in enumerate(elements)}
    by_pair: dict[frozenset[int], list[str]] = defaultdict(list)
    for a, b, rel in conns:
        if a in index and b in index:
            by_pair[frozenset((index[a], index[b]))].append(
                f"{O.model_base(model_id)}IfcRelConnectsPathElements_{rel}"
            )
    link_connections(sm.corners, by_pair)
    sm.rank_faces()
    return sm


def _emit_storey(t: Triples, sm: StoreyMap, rules: Rules) -> None:
    st = sm.storey
    t.a(st.iri, O.BOT + "Storey")
    t.label(st.iri, st.label)
    t.add(st.iri, O.STOREY_CRS, st.crs)
    t.double(st.iri, O.ELEVATION, st.elevation)
    t.double(st.iri, O.CUT_HEIGHT, sm.cut_height)
    t.double(st.iri, O.MIN_FACE_LENGTH, sm.min_face_length)
    if st.synthetic_for is not None:
        t.add(st.iri, O.SYNTHETIC_FOR, st.synthetic_for)
        t.comment(
            st.iri,
            "Synthetic storey: the model has elements outside any IfcBuildingStorey; "
            "this is their container's frame.",
        )
    if st.parent is not None:
        t.add(st.parent, O.BOT + "hasStorey", st.iri)
    for iri, el in zip(sm.iris, sm.elements, strict=True):
        e = el.entity
        t.a(iri, O.BOT + "Element")
        t.text(iri, O.GLOBAL_ID, e.GlobalId)
        t.text(iri, O.IFC_CLASS, e.is_a())
        if getattr(e, "Name", None):
            t.label(iri, e.Name)
        t.boolean(iri, O.IS_GLASS, el.rule.glass)
        t.add(st.iri, O.BOT + "containsElement", iri)
    sensors = [el.rule.perceived_by for el in sm.elements]
    for k, c in enumerate(sm.corners):
        iri = sm.corner_iri(k)
        common = set.intersection(*(set(sensors[o]) for o in c.owners)) if not c.collinear else set()
        t.feature(
            iri,
            O.CORNER,
            [sm.iris[o] for o in c.owners],
            st.iri,
            st.crs,
            shapely.Point(c.point),
            tuple(sorted(common)),
        )
        t.boolean(iri, O.COLLINEAR, c.collinear)
        for rel in c.connections:
            t.add(iri, O.CONNECTED_BY, rel)
    for i, f in enumerate(sm.faces):
        iri = sm.face_iri(i)
        t.feature(
            iri,
            O.WALL_FACE,
            [sm.iris[f.owner]],
            st.iri,
            st.crs,
            shapely.LineString(f.coords),
            sensors[f.owner],
        )
        if f.start is not None:
            t.add(iri, O.START_CORNER, sm.corner_iri(f.start))
        if f.end is not None:
            t.add(iri, O.END_CORNER, sm.corner_iri(f.end))
    for col in sm.columns:
        iri = f"{sm.iris[col.element]}/footprint"
        t.feature(iri, O.COLUMN, [sm.iris[col.element]], st.iri, st.crs, col.polygon, sensors[col.element])
        t.text(iri, O.FOOTPRINT_SOURCE, col.source)


def _emit_spaces(
    t: Triples, ifc_file: object, model_id: str, mapped: dict[int, str], storeys: dict[int, str]
) -> int:
    """bot:Space links from IfcRelSpaceBoundary and from containment in spaces."""
    from bimloc.ingest.robotmap.frames import spatial_parent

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
        t.a(iri, O.BOT + "Space")
        if space.Name:
            t.label(iri, space.Name)
        parent = spatial_parent(space)
        if parent is not None and parent.id() in storeys:
            t.add(storeys[parent.id()], O.BOT + "hasSpace", iri)
    for sid, how, eid in sorted(links):
        space_iri = element_iri(model_id, ifc_file.by_id(sid))
        t.add(space_iri, O.BOT + how, mapped[eid])
        if how == "containsElement":
            t.add(mapped[eid], O.IN_SPACE, space_iri)
    return len(spaces)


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
            _storey_map(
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
    for sm in storeys:
        _emit_storey(t, sm, rules)
    mapped = {e.entity.id(): iri for sm in storeys for e, iri in zip(sm.elements, sm.iris, strict=True)}
    n_spaces = _emit_spaces(
        t, ifc_file, model_id, mapped, {sm.storey.step_id: sm.storey.iri for sm in storeys}
    )
    data = t.ntriples()
    return MapResult(
        data, _summary(storeys, conns, len(t.items), n_spaces, t_mesh, time.perf_counter() - t0), storeys
    )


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
