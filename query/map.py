"""Reading the robot map: the queries the robot, the simulator and the comparison need.

``storey_features`` fetches a storey's whole map once; ``near`` is the robot's per-step question
("features perceivable by my sensor within r of this pose"). Both return :class:`MapFeature`.
"""

from __future__ import annotations

import pyoxigraph as ox
import shapely

from bimloc import ontology as O
from bimloc.errors import BimlocError
from bimloc.query.features import MapFeature
from bimloc.query.store import GraphStore

_FEATURES = (
    O.sparql_prefixes()
    + """
SELECT ?f ?kind ?wkt ?el ?gid ?cls ?glass ?on ?storey WHERE {
  ?f blc:inStorey ?storey ; a ?kind ; blc:represents ?el ; geo:hasGeometry/geo:asWKT ?wkt .
  VALUES ?kind { blc:WallFaceFeature blc:CornerFeature blc:ColumnFeature }
  ?el blc:globalId ?gid ; blc:ifcClass ?cls .
  OPTIONAL { ?el blc:isGlass ?glass }
  BIND(EXISTS { ?f blc:perceivable_by ?sensor } AS ?on)
}
"""
)

_STOREYS = (
    O.sparql_prefixes()
    + """
SELECT ?storey ?label ?crs WHERE { ?storey a bot:Storey ; blc:crs ?crs . OPTIONAL { ?storey rdfs:label ?label } }
"""
)


def resolve_storey(store: GraphStore, storey: str) -> str:
    """A storey IRI from an IRI or a name; a name shared by several models is refused."""
    rows = store.query(_STOREYS)
    assert isinstance(rows, list)
    hits = {
        r["storey"].value
        for r in rows
        if r["storey"].value == storey or ("label" in r and r["label"].value == storey)
    }
    if not hits:
        names = sorted({r["label"].value for r in rows if "label" in r})
        raise BimlocError(
            f"no storey {storey!r} in the store (storeys: {', '.join(names) or 'none'})", store.location
        )
    if len(hits) > 1:
        raise BimlocError(
            f"storey name {storey!r} is ambiguous; pass its IRI: {', '.join(sorted(hits))}", store.location
        )
    return hits.pop()


def storey_features(store: GraphStore, storey: str, sensor: str = "lidar2d") -> list[MapFeature]:
    """Every map feature of a storey, perceivable or not (``MapFeature.perceivable`` says)."""
    storey_iri = resolve_storey(store, storey)
    sensor_iri = O.SENSORS.get(sensor, sensor)
    rows = store.query(_FEATURES, {"storey": ox.NamedNode(storey_iri), "sensor": ox.NamedNode(sensor_iri)})
    assert isinstance(rows, list)
    by_iri: dict[str, list[dict]] = {}
    for r in rows:
        by_iri.setdefault(r["f"].value, []).append(r)
    out = []
    for iri, rs in by_iri.items():
        r = rs[0]
        els = tuple(sorted(x["el"].value for x in rs))
        first = next(x for x in rs if x["el"].value == els[0])
        out.append(
            MapFeature(
                iri=iri,
                kind=O.KIND_OF[r["kind"].value],
                geometry=shapely.from_wkt(O.split_wkt(r["wkt"].value)[1]),
                element=els[0],
                global_id=first["gid"].value,
                ifc_class=first["cls"].value,
                perceivable=r["on"].value == "true",
                glass="glass" in r and r["glass"].value == "true",
                elements=els,
            )
        )
    return out


def near(
    store: GraphStore, storey: str, x: float, y: float, radius: float = 6.0, sensor: str = "lidar2d"
) -> list[MapFeature]:
    """Features perceivable by ``sensor`` within ``radius`` metres of (x, y). Naive scan; the
    indexed path lives in :mod:`bimloc.query.index`."""
    p = shapely.Point(x, y)
    return [
        f
        for f in storey_features(store, storey, sensor)
        if f.perceivable and f.geometry.distance(p) <= radius
    ]
