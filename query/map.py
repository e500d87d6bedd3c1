"""Reading the robot map: the queries the robot, the simulator and the comparison need.

``storey_features`` fetches a storey's whole map; ``near`` is the robot's per-step question
("features perceivable by my sensor within r of this pose"). Both return :class:`MapFeature`.

``near`` takes its candidates from the storey's STRtree (:mod:`bimloc.query.index`, rebuilt
when the store changes) and asks the store ONE question: which of them are perceivable by the
sensor right now. Static attributes (geometry, element, class) come from the index, so a
feature switched off by ``bimloc features disable`` disappears at the next call even though
no index was touched.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Hashable, Sequence

import pyoxigraph as ox

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.query.features import MapFeature
from bimloc.query.index import MapIndex, StoreyMap, cached, carry, last_marker, map_index, version
from bimloc.query.store import GraphStore

_STOREYS = (
    ontology.sparql_prefixes()
    + """
SELECT ?storey ?label ?crs WHERE { ?storey a bot:Storey ; blc:crs ?crs . OPTIONAL { ?storey rdfs:label ?label } }
"""
)
_MIN_FACE = ontology.sparql_prefixes() + "SELECT * WHERE { ?storey blc:minFaceLength ?len }"
_CRS = ontology.sparql_prefixes() + "SELECT ?storey ?crs WHERE { ?storey blc:crs ?crs }"
_STOREY_PERCEIVABLE = (
    ontology.sparql_prefixes()
    + "SELECT ?f ?storey ?sensor WHERE { ?f blc:inStorey ?storey ; blc:perceivable_by ?sensor }"
)
# A remote store has no write counter: the catalog's commit markers say when models changed.
_STAMP = (
    ontology.sparql_prefixes()
    + f"""SELECT (CONCAT(STR(MAX(?t)), "/", STR(COUNT(?m))) AS ?stamp) WHERE {{
  GRAPH <{ontology.CATALOG_GRAPH}> {{ ?m blc:complete true . OPTIONAL {{ ?m prov:generatedAtTime ?t }} }} }}"""
)
# The remote robot question: which candidates are perceivable now, and the catalog stamp, in
# one round trip (no GeoSPARQL namespace in the text: nothing for a rewrite to look at).
_PERCEIVABLE_STAMPED = (
    f"PREFIX blc: <{ontology.BLC}> PREFIX prov: <{ontology.PROV}>\n"
    + "SELECT ?f ?stamp ?sensor WHERE { { VALUES ?f { %s } ?f blc:perceivable_by ?sensor } UNION { "
    + _STAMP.split("\n", len(ontology.PREFIXES))[-1]
    + " } }"
)


def _pick(rows: list[dict], storey: str, location: str) -> str:
    hits = {
        r["storey"].value
        for r in rows
        if r["storey"].value == storey or ("label" in r and r["label"].value == storey)
    }
    if not hits:
        names = sorted({r["label"].value for r in rows if "label" in r})
        raise BimlocError(
            f"no storey {storey!r} in the store (storeys: {', '.join(names) or 'none'})", location
        )
    if len(hits) > 1:
        raise BimlocError(
            f"storey name {storey!r} is ambiguous; pass its IRI: {', '.join(sorted(hits))}", location
        )
    return hits.pop()


def resolve_storey(store: GraphStore, storey: str) -> str:
    """A storey IRI from an IRI or a name; a name shared by several models is refused."""
    rows = store.select(_STOREYS)
    return _pick(rows, storey, store.location)


def min_face_length(store: GraphStore, storey_iri: str, default: float = 1.2) -> float:
    """The storey's ``blc:minFaceLength`` in metres (the shortest wall face worth matching);
    the paper's 1.2 m if it has none."""
    rows = store.select(_MIN_FACE, {"storey": ox.NamedNode(storey_iri)})
    return float(rows[0]["len"].value) if rows else default


def storey_crs(store: GraphStore, storey_iri: str) -> str | None:
    """The IRI of the storey's local frame (its ``blc:crs``), or None."""
    rows = store.select(_CRS, {"storey": ox.NamedNode(storey_iri)})
    return rows[0]["crs"].value if rows else None


class _Storeys(list):
    """The store's storey rows, cached per map generation like the indexes."""


def _resolve_cached(store: GraphStore, storey: str, marker: Hashable) -> str:
    rows = cached(store, _Storeys, marker, lambda s: _Storeys(s.select(_STOREYS)))
    return _pick(rows, storey, store.location)


def _sensor(sensor: str) -> ox.NamedNode:
    from bimloc.query.toggle import sensor_iri  # checks it is an IRI (a one-line error if not)

    return ox.NamedNode(sensor_iri(sensor))


def storey_features(store: GraphStore, storey: str, sensor: str = "lidar2d") -> list[MapFeature]:
    """Every map feature of a storey, perceivable or not (``MapFeature.perceivable`` says)."""
    marker = _marker(store)
    storey_iri = _resolve_cached(store, storey, marker)
    sm = map_index(store, marker if version(store) is None else None).storey(storey_iri)
    on = perceivable(store, storey_iri, sensor)
    return [f if f.iri in on else dataclasses.replace(f, perceivable=False) for f in sm.features]


def _marker(store: GraphStore) -> Hashable:
    v = version(store)
    if v is not None:
        return v
    rows = store.select(_STAMP)
    return rows[0]["stamp"].value if rows and "stamp" in rows[0] else ""


def _values(sm: StoreyMap, idx) -> str:
    return " ".join(f"<{sm.iris[i]}>" for i in idx)


def near(
    store: GraphStore, storey: str, x: float, y: float, radius: float = 6.0, sensor: str = "lidar2d"
) -> list[MapFeature]:
    """Features perceivable by ``sensor`` whose geometry lies within ``radius`` metres of
    (x, y) in the storey frame, ordered by IRI."""
    if not radius >= 0:
        raise BimlocError(f"radius must be a non-negative number of metres, got {radius!r}")
    if not math.isfinite(x) or not math.isfinite(y):
        raise BimlocError(f"the position must be finite metres in the storey frame, got x={x!r} y={y!r}")
    remote = version(store) is None
    # remote: reuse the last index and check its marker in the same round trip (below)
    marker = (last_marker(store, MapIndex) if remote else None) or _marker(store)
    storey_iri = _resolve_cached(store, storey, marker)
    idx: MapIndex = map_index(store, marker if remote else None)
    sm = idx.storey(storey_iri)
    hits = sm.within(float(x), float(y), float(radius))
    if len(hits) == 0:
        return []
    if not remote:
        on = perceivable(store, storey_iri, sensor)
        return [sm.features[i] for i in hits if sm.iris[i] in on]
    rows = store.select(_PERCEIVABLE_STAMPED % _values(sm, hits), {"sensor": _sensor(sensor)})
    stamp = next((r["stamp"].value for r in rows if "stamp" in r), "")
    if stamp != marker:  # a model changed since the index was built: rebuild, ask again
        map_index(store, stamp)
        return near(store, storey, x, y, radius, sensor)
    on_remote = {r["f"].value for r in rows if "f" in r}
    return [sm.features[i] for i in hits if sm.iris[i] in on_remote]


def near_is_cached(store: GraphStore, sensor: str = "lidar2d") -> bool:
    """Whether :func:`near` on this embedded store answers from its caches alone (the map
    index, the storeys and ``sensor``'s perceivable set all current): no scan, no build, a
    fraction of a millisecond. False for a remote store (it asks the endpoint)."""
    v = version(store)
    return (
        v is not None
        and last_marker(store, MapIndex) == v
        and last_marker(store, _Storeys) == v
        and last_marker(store, ("perceivable", sensor)) == store.map_generation
    )


def switched(store: GraphStore, before: int | None, features: Sequence[str]) -> None:
    """Carry an embedded store's perceivable sets through one switch of ``features``
    (:mod:`bimloc.query.toggle`) that moved its map generation from ``before`` to ``before +
    1``: only those features are asked again. Otherwise the next near query scans every
    ``blc:perceivable_by`` of the store, holding the GIL while the switch's event goes out to
    the robots."""
    if before is None or store.map_generation != before + 1:
        return  # another write came in between (or a remote store): the sets are built again
    pred, switched_iris = ox.NamedNode(ontology.PERCEIVABLE_BY), frozenset(features)

    def update(kind: Hashable, on: frozenset[str]) -> frozenset[str] | None:
        if not (isinstance(kind, tuple) and len(kind) == 2 and kind[0] == "perceivable"):
            return None
        sensor = _sensor(kind[1])
        now = {
            f
            for f in switched_iris
            if next(iter(store.quads(ox.NamedNode(f), pred, sensor)), None) is not None
        }
        return (on - switched_iris) | now

    carry(store, before, before + 1, update)


def perceivable(store: GraphStore, storey_iri: str, sensor: str) -> frozenset[str]:
    """Features perceivable by ``sensor`` now (at least those of ``storey_iri``). On an
    embedded store: one scan of ``blc:perceivable_by`` per sensor per map generation. Every
    write that may change the map (a switch too) bumps it, so the set is never stale; a switch
    carries the set forward itself (:func:`switched`)."""
    if version(store) is not None:

        def scan(s: GraphStore) -> frozenset[str]:
            quads = s.quads(None, ox.NamedNode(ontology.PERCEIVABLE_BY), _sensor(sensor))
            return frozenset(q.subject.value for q in quads)

        return cached(store, ("perceivable", sensor), store.map_generation, scan)

    def ask(s: GraphStore) -> frozenset[str]:
        rows = s.select(_STOREY_PERCEIVABLE, {"storey": ox.NamedNode(storey_iri), "sensor": _sensor(sensor)})
        return frozenset(r["f"].value for r in rows)

    return cached(store, ("perceivable", storey_iri, sensor), _marker(store), ask)
