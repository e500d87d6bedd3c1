"""Spatial indexes over a store's geometry literals, rebuilt when the store changes.

Two views of one store, each an STRtree built once per map generation (every write through an
embedded store that may change the map bumps ``GraphStore.index_generation``; a localizer's
association batch and a switch do not, so a fleet writing its runs keeps the index; a remote store, whose
generation is None, is keyed by a version marker the caller supplies):

- :class:`GeometryIndex`: every ``geo:asWKT`` / ``geo:asGML`` literal, with the geometry node
  and feature (``geo:hasDefaultGeometry``) that carry it, for the GeoSPARQL query rewrite and
  the topology properties;
- :class:`MapIndex`: the robot map's features per storey, with their static attributes, for
  :func:`bimloc.query.map.near`.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import pyoxigraph as ox
import shapely
from shapely.geometry.base import BaseGeometry

from bimloc import ontology
from bimloc.query.features import MapFeature
from bimloc.query.geosparql.wkt import Geo, parse_term
from bimloc.query.store import GraphStore

_GEOMETRIES = ontology.sparql_prefixes() + "SELECT DISTINCT ?g ?lit WHERE { ?g geo:asWKT|geo:asGML ?lit }"
_DEFAULTS = ontology.sparql_prefixes() + "SELECT DISTINCT ?f ?g WHERE { ?f geo:hasDefaultGeometry ?g }"
MAP_FEATURES = (
    ontology.sparql_prefixes()
    + """
SELECT ?f ?kind ?wkt ?el ?gid ?cls ?glass ?storey WHERE {
  ?f blc:inStorey ?storey ; a ?kind ; blc:represents ?el ; geo:hasGeometry/geo:asWKT ?wkt .
  VALUES ?kind { blc:WallFaceFeature blc:CornerFeature blc:ColumnFeature }
  ?el blc:globalId ?gid ; blc:ifcClass ?cls .
  OPTIONAL { ?el blc:isGlass ?glass }
}
"""
)


def _tree(geoms: list[BaseGeometry]) -> shapely.STRtree:
    return shapely.STRtree(np.asarray(geoms, dtype=object) if geoms else np.empty(0, dtype=object))


@dataclass(eq=False)
class GeometryIndex:
    """All geometry literals of a store. ``literals[i]`` is the term, ``geos[i]`` its parse."""

    literals: list[ox.Literal]
    geos: list[Geo]
    nodes: dict[str, list[int]]  # geometry node IRI -> its literals (asWKT and asGML)
    defaults: dict[str, list[str]]  # feature IRI -> its default geometry node IRIs
    tree: shapely.STRtree = field(init=False)
    frames: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.tree = _tree([g.geom for g in self.geos])
        self.frames = np.asarray([g.frame for g in self.geos], dtype=object)

    @classmethod
    def build(cls, store: GraphStore) -> GeometryIndex:
        rows = store.select(_GEOMETRIES)
        literals: list[ox.Literal] = []
        geos: list[Geo] = []
        seen: dict[ox.Literal, int] = {}
        nodes: dict[str, list[int]] = {}
        for r in rows:
            lit = r["lit"]
            i = seen.get(lit)  # type: ignore[arg-type]
            if i is None:
                g = parse_term(lit)
                if g is None:
                    continue
                i = seen[lit] = len(literals)  # type: ignore[index]
                literals.append(lit)  # type: ignore[arg-type]
                geos.append(g)
            if isinstance(r["g"], ox.NamedNode):
                nodes.setdefault(r["g"].value, []).append(i)
        drows = store.select(_DEFAULTS)
        defaults: dict[str, list[str]] = {}
        for r in drows:
            if isinstance(r["f"], ox.NamedNode) and isinstance(r["g"], ox.NamedNode):
                defaults.setdefault(r["f"].value, []).append(r["g"].value)
        return cls(literals, geos, nodes, defaults)

    def candidates(
        self,
        geom: BaseGeometry,
        frame: str,
        predicate: str | None = "intersects",
        distance: float | None = None,
    ) -> np.ndarray:
        """Indices of literals in ``frame`` that may satisfy ``predicate`` with ``geom``
        (``dwithin`` takes ``distance``; ``None`` means bounding boxes only)."""
        if len(self.literals) == 0:
            return np.empty(0, dtype=np.intp)
        if predicate == "dwithin":
            idx = self.tree.query(geom, predicate="dwithin", distance=distance)
        else:
            idx = self.tree.query(geom, predicate=predicate)
        return idx[self.frames[idx] == frame]


@dataclass
class StoreyMap:
    """One storey's features: ``features[i]`` (perceivable flag unset) has ``geoms[i]``."""

    features: list[MapFeature]
    iris: list[str]
    tree: shapely.STRtree

    @classmethod
    def of(cls, features: list[MapFeature]) -> StoreyMap:
        """The index of ``features`` (sorted by IRI, as the store's index keeps them)."""
        feats = sorted(features, key=lambda f: f.iri)
        return cls(feats, [f.iri for f in feats], _tree([f.geometry for f in feats]))

    def within(self, x: float, y: float, radius: float) -> np.ndarray:
        """Indices of features whose geometry lies within ``radius`` of (x, y) (exact)."""
        if not self.features:
            return np.empty(0, dtype=np.intp)
        return np.sort(self.tree.query(shapely.Point(x, y), predicate="dwithin", distance=radius))


def group_features(rows: list[dict[str, str]]) -> dict[str, list[MapFeature]]:
    """MapFeatures per storey IRI from :data:`MAP_FEATURES`-shaped rows of strings (a corner
    joins several elements: one row each). ``perceivable`` is left True: it is per sensor."""
    by_iri: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        by_iri.setdefault(r["f"], []).append(r)
    firsts = [rs[0] for rs in by_iri.values()]
    geoms = shapely.from_wkt(
        np.array([ontology.split_wkt(r["wkt"])[1] for r in firsts], dtype=object), on_invalid="ignore"
    )
    out: dict[str, list[MapFeature]] = {}
    for (iri, rs), g in zip(by_iri.items(), geoms, strict=True):
        if g is None:
            continue
        els = tuple(sorted({x["el"] for x in rs}))
        first = next(x for x in rs if x["el"] == els[0])
        out.setdefault(rs[0]["storey"], []).append(
            MapFeature(
                iri=iri,
                kind=ontology.KIND_OF[rs[0]["kind"]],
                geometry=g,
                element=els[0],
                global_id=first["gid"],
                ifc_class=first["cls"],
                glass=first.get("glass") == "true",
                elements=els,
            )
        )
    return out


def _objects(store: GraphStore, predicate: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for q in store.quads(None, ox.NamedNode(predicate)):
        out.setdefault(q.subject.value, []).append(q.object.value)
    return out


def scanned_rows(store: GraphStore) -> list[dict[str, str]]:
    """The rows of :data:`MAP_FEATURES`, read by predicate scans over all graphs: on a store
    this process owns, several times faster than the SPARQL join on a large map, with the same
    result."""
    kinds = {
        q.subject.value: k
        for k in ontology.FEATURE_KINDS.values()
        for q in store.quads(None, ox.NamedNode(ontology.RDF + "type"), ox.NamedNode(k))
    }
    storey, geom, wkt = (
        _objects(store, ontology.IN_STOREY),
        _objects(store, ontology.HAS_GEOMETRY),
        _objects(store, ontology.AS_WKT),
    )
    reps, gid, cls = (
        _objects(store, ontology.REPRESENTS),
        _objects(store, ontology.GLOBAL_ID),
        _objects(store, ontology.IFC_CLASS),
    )
    glass = _objects(store, ontology.IS_GLASS)
    rows = []
    for f, kind in kinds.items():
        for st in storey.get(f, ()):
            for g in geom.get(f, ()):
                for w in wkt.get(g, ()):
                    for el in reps.get(f, ()):
                        for gi in gid.get(el, ()):
                            for c in cls.get(el, ()):
                                row = {
                                    "f": f,
                                    "kind": kind,
                                    "storey": st,
                                    "wkt": w,
                                    "el": el,
                                    "gid": gi,
                                    "cls": c,
                                }
                                for gl in glass.get(el, ())[:1]:
                                    row["glass"] = gl
                                rows.append(row)
    return rows


def map_fingerprint(store: GraphStore) -> str:
    """What the map index is built from, condensed: a write that leaves it unchanged (a feature
    switched off, a run written back) keeps the index instead of rebuilding it. Geometry and
    storey membership are hashed; other attributes change only with a model commit, whose
    catalog marker is part of the fingerprint. Empty for a store others write (it scans)."""
    if store.generation is None:
        return ""
    h = 0
    n = 0
    for p in (ontology.AS_WKT, ontology.IN_STOREY, ontology.REPRESENTS):
        for q in store.quads(None, ox.NamedNode(p)):
            h ^= hash((q.subject.value, p, q.object.value))
            n += 1
    catalog = [
        (q.subject.value, q.object.value)
        for q in store.quads(None, None, None, ox.NamedNode(ontology.CATALOG_GRAPH))
    ]
    return f"{n}:{h}:{hash(tuple(sorted(catalog)))}"


@dataclass(eq=False)
class MapIndex:
    """Every storey's features with their spatial index, built by one scan of the store and kept
    while the map's fingerprint (:func:`map_fingerprint`) stays the same."""

    storeys: dict[str, StoreyMap]
    fingerprint: str = ""

    @classmethod
    def build(cls, store: GraphStore, fingerprint: str = "") -> MapIndex:
        if store.generation is not None:  # in-process scans
            rows = scanned_rows(store)
        else:
            rows = [{k: v.value for k, v in r.items()} for r in store.select(MAP_FEATURES)]
        storeys = {}
        for storey, feats in group_features(rows).items():
            storeys[storey] = StoreyMap.of(feats)
        return cls(storeys, fingerprint)

    def storey(self, iri: str) -> StoreyMap:
        """The storey's features (an empty map for a storey with none)."""
        return self.storeys.get(iri) or StoreyMap([], [], _tree([]))


T = TypeVar("T")
_BUILD = threading.RLock()  # one index build at a time (builds call cached() for their parts)
_CACHE: weakref.WeakKeyDictionary[object, dict[Hashable, tuple[Hashable, object]]] = (
    weakref.WeakKeyDictionary()
)


def version(store: GraphStore) -> Hashable | None:
    """What a cached index is keyed on: the store's counter of writes that may change the map's
    features, geometry or storeys (a switch does not), or None where the store cannot say (a
    remote endpoint: callers pass their own marker)."""
    return store.index_generation


def cached(store: GraphStore, kind: Hashable, marker: Hashable, build: Callable[[GraphStore], T]) -> T:
    """The ``kind`` cache entry of ``store`` for ``marker``, built again when the marker moves.
    Concurrent callers (the endpoint's worker threads) wait for one build instead of each
    starting their own."""
    slot = _CACHE.setdefault(store, {})
    hit = slot.get(kind)
    if hit is not None and hit[0] == marker:
        return hit[1]  # type: ignore[return-value]
    with _BUILD:
        hit = slot.get(kind)
        if hit is not None and hit[0] == marker:
            return hit[1]  # type: ignore[return-value]
        idx = build(store)
        slot[kind] = (marker, idx)
        return idx


def carry(store: GraphStore, old: Hashable, new: Hashable, update: Callable[[Hashable, Any], Any]) -> None:
    """Move the cache entries of ``store`` built for ``old`` to ``new`` as ``update(kind,
    value)`` makes them (None: the entry is left to be built again). For a write whose effect
    on an entry is known and small, so that the next reader does not rebuild it."""
    with _BUILD:
        slot = _CACHE.get(store)
        for kind, (marker, value) in list((slot or {}).items()):
            if marker == old:
                moved = update(kind, value)
                if moved is not None:
                    slot[kind] = (new, moved)  # type: ignore[index]


def last_marker(store: GraphStore, kind: Hashable) -> Hashable | None:
    """The marker the cached ``kind`` index of ``store`` was built for (None: not built)."""
    hit = _CACHE.get(store, {}).get(kind)
    return None if hit is None else hit[0]


def geometry_index(store: GraphStore) -> GeometryIndex:
    """The store's geometry index, current as of its map generation."""
    return cached(store, GeometryIndex, version(store), GeometryIndex.build)


def map_index(store: GraphStore, marker: Hashable | None = None) -> MapIndex:
    """The store's map index; ``marker`` overrides the generation (remote stores). After a
    write, the index is kept if the map's fingerprint did not change."""
    if marker is not None:
        return cached(store, MapIndex, marker, MapIndex.build)

    def rebuild(s: GraphStore) -> MapIndex:
        fp = map_fingerprint(s)
        hit = _CACHE.get(s, {}).get(MapIndex)
        old = hit[1] if hit is not None else None
        return old if isinstance(old, MapIndex) and old.fingerprint == fp else MapIndex.build(s, fp)

    return cached(store, MapIndex, version(store), rebuild)
