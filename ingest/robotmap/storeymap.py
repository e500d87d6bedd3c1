"""One storey's map as shapely geometry: the element cuts at the scan height, the visible wall
faces with their shared corners, and the column footprints (before any RDF)."""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np
import shapely

from bimloc import ontology
from bimloc.ingest.robotmap.columns import footprint, profile_footprint
from bimloc.ingest.robotmap.config import MapConfig
from bimloc.ingest.robotmap.corners import Corner, Face, faces_and_corners, link_connections
from bimloc.ingest.robotmap.elements import Element, axis_line
from bimloc.ingest.robotmap.frames import Storey, element_iri
from bimloc.ingest.robotmap.mesh import Mesh, section, z_range
from bimloc.ingest.robotmap.rules import Rules
from bimloc.ingest.robotmap.walls import Outline, visible_rings, wall_axis


@dataclass
class Column:
    """A column's footprint (storey frame, metres), from its extruded profile or from the cut
    section of its body."""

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
    unmeshed: list[int] = field(default_factory=list)  # elements ifcopenshell could not mesh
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


def storey_map(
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
    """One storey's map from its elements' meshes: each element cut at the sensor height above the
    floor most walls stand on (``cfg``, ``rules``), wall outlines and column footprints, their
    visible faces and the corners between them, linked to the model's wall connections."""
    w2f = storey.world_to_frame
    height = cfg.cut_height if cfg.cut_height is not None else rules.mounting_height
    floor = floor_offset(elements, meshes, w2f) if cfg.follow_floor else 0.0
    sm = StoreyMap(
        storey, floor + height, min_len, elements, [element_iri(model_id, e.entity) for e in elements]
    )
    sm.floor = floor
    for i, el in enumerate(elements):
        if not any(src.id() in meshes for src in el.sources):
            sm.unmeshed.append(i)
            continue
        cut = _cut(el, meshes, w2f, sm.cut_height)
        if cut.is_empty:
            sm.uncut.append(i)
            continue
        if ontology.WALL_FACE in el.rule.kinds:
            axis = axis_line(el, w2f, unit_scale) or wall_axis(cut)
            sm.outlines.append(Outline(i, sm.iris[i], True, cut, axis))
        if ontology.COLUMN in el.rule.kinds:
            prof = profile_footprint(el.entity, el.matrix, w2f, unit_scale)
            poly, source = footprint(prof, cut)
            if poly is not None:
                sm.columns.append(Column(i, poly, source))
                sm.outlines.append(Outline(i, sm.iris[i], False, shapely.MultiPolygon([poly])))
    rings = visible_rings(sm.outlines, cfg.walls)
    corner_walls = {i for i, el in enumerate(elements) if ontology.CORNER in el.rule.kinds}
    sm.faces, sm.corners = faces_and_corners(rings, corner_walls, cfg.walls)
    index = {e.entity.id(): i for i, e in enumerate(elements)}
    by_pair: dict[frozenset[int], list[str]] = defaultdict(list)
    for a, b, rel in conns:
        if a in index and b in index:
            by_pair[frozenset((index[a], index[b]))].append(
                f"{ontology.model_base(model_id)}IfcRelConnectsPathElements_{rel}"
            )
    link_connections(sm.corners, by_pair)
    sm.rank_faces()
    return sm
