"""``bimloc export``: the robot map out of the store, for people and other tools.

JSON-LD with a ``@context`` gives the paper's property graph (short keys such as ``represents``,
``perceivable_by``, ``asWKT``); Turtle and N-Quads are the plain RDF; GeoJSON gives one
FeatureCollection per storey for GIS tools. Everything is read through SPARQL, so a remote store
works the same as the embedded one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import pyoxigraph as ox
import typer

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.core.files import write_atomic
from bimloc.core.progress import Progress, bars
from bimloc.query.georef import MapTransform, epsg_code, map_transform, transform_points
from bimloc.query.open import opened
from bimloc.query.store import GraphStore

FORMATS = ("jsonld", "ttl", "nq", "geojson", "nav2")

_MAP_GRAPHS = (
    ontology.sparql_prefixes()
    + "SELECT DISTINCT ?g WHERE { GRAPH ?g { ?storey a bot:Storey ; blc:crs ?crs } } ORDER BY ?g"
)
_QUADS = "SELECT ?s ?p ?o ?g WHERE { GRAPH ?g { ?s ?p ?o } }"  # ?g projected: pyoxigraph binds only those
_STOREYS = (
    ontology.sparql_prefixes()
    + "SELECT ?storey ?label ?crs ?g WHERE { GRAPH ?g { ?storey a bot:Storey ; blc:crs ?crs . "
    "OPTIONAL { ?storey rdfs:label ?label } } } ORDER BY ?storey"
)

# Terms of the property graph: the paper's names, typed so values read as plain JSON.
_ID = {"@type": "@id"}
CONTEXT: dict[str, object] = {
    **{p: ns for p, ns in ontology.PREFIXES.items() if p not in ("express", "list", "sh", "owl")},
    "ObjectFeatureRepresentation": "blc:ObjectFeatureRepresentation",
    "WallFaceFeature": "blc:WallFaceFeature",
    "CornerFeature": "blc:CornerFeature",
    "ColumnFeature": "blc:ColumnFeature",
    "Storey": "bot:Storey",
    "Building": "bot:Building",
    "Space": "bot:Space",
    "Element": "bot:Element",
    "Feature": "geo:Feature",
    "Geometry": "geo:Geometry",
    "label": "rdfs:label",
    "comment": "rdfs:comment",
    "represents": {"@id": "blc:represents", **_ID},
    "represented_by": {"@id": "blc:represented_by", **_ID},
    "perceivable_by": {"@id": "blc:perceivable_by", **_ID},
    "disabled_for": {"@id": "blc:disabled_for", **_ID},
    "inStorey": {"@id": "blc:inStorey", **_ID},
    "inSpace": {"@id": "blc:inSpace", **_ID},
    "startCorner": {"@id": "blc:startCorner", **_ID},
    "endCorner": {"@id": "blc:endCorner", **_ID},
    "connectedBy": {"@id": "blc:connectedBy", **_ID},
    "crs": {"@id": "blc:crs", **_ID},
    "syntheticStoreyFor": {"@id": "blc:syntheticStoreyFor", **_ID},
    "hasStorey": {"@id": "bot:hasStorey", **_ID},
    "hasSpace": {"@id": "bot:hasSpace", **_ID},
    "containsElement": {"@id": "bot:containsElement", **_ID},
    "adjacentElement": {"@id": "bot:adjacentElement", **_ID},
    "hasGeometry": {"@id": "geo:hasGeometry", **_ID},
    "hasDefaultGeometry": {"@id": "geo:hasDefaultGeometry", **_ID},
    "asWKT": {"@id": "geo:asWKT", "@type": "geo:wktLiteral"},
    "globalId": "blc:globalId",
    "ifcClass": "blc:ifcClass",
    "isGlass": {"@id": "blc:isGlass", "@type": "xsd:boolean"},
    "collinear": {"@id": "blc:collinear", "@type": "xsd:boolean"},
    "footprintSource": "blc:footprintSource",
    "elevation": {"@id": "blc:elevation", "@type": "xsd:double"},
    "cutHeight": {"@id": "blc:cutHeight", "@type": "xsd:double"},
    "minFaceLength": {"@id": "blc:minFaceLength", "@type": "xsd:double"},
}


def map_graphs(store: GraphStore, model: str | None = None) -> list[str]:
    """The map graphs in the store (one model's, with ``model``)."""
    rows = store.select(_MAP_GRAPHS)
    graphs = [r["g"].value for r in rows]
    if model is None:
        if not graphs:
            raise BimlocError("the store holds no robot map (run `bimloc ingest` first)", store.location)
        return graphs
    wanted = ontology.map_graph(model)
    if wanted not in graphs:
        models = ", ".join(g.split("/graph/")[1].rsplit("/", 1)[0] for g in graphs) or "none"
        raise BimlocError(f"no map for model {model!r} in the store (models: {models})", store.location)
    return [wanted]


def quads(store: GraphStore, graphs: list[str]) -> list[ox.Quad]:
    """Every quad of ``graphs`` (by a query, so it works on any store)."""
    out = []
    for g in graphs:
        rows = store.select(_QUADS, {"g": ox.NamedNode(g)})
        gn = ox.NamedNode(g)
        out.extend(ox.Quad(r["s"], r["p"], r["o"], gn) for r in rows)
    return out


def _expand(curie: str) -> str:
    prefix, _, local = curie.partition(":")
    ns = CONTEXT.get(prefix)
    return ns + local if isinstance(ns, str) and local else curie


def _term_iri(value: object) -> str:
    return _expand(value["@id"] if isinstance(value, dict) else str(value))


_TERMS = {_term_iri(v): k for k, v in CONTEXT.items() if k not in ontology.PREFIXES}


def _compact(iri: str) -> str:
    if iri in _TERMS:
        return _TERMS[iri]
    for prefix, ns in ontology.PREFIXES.items():
        if iri.startswith(ns) and prefix in CONTEXT:
            return f"{prefix}:{iri[len(ns) :]}"
    return iri


def _coerced(term_def: object) -> str | None:
    """The type a context term coerces its values to: "@id" or a datatype IRI."""
    if not isinstance(term_def, dict) or "@type" not in term_def:
        return None
    kind = term_def["@type"]
    return kind if kind == "@id" else _expand(kind)


def jsonld(triples: list[ox.Quad]) -> dict:
    """A compacted JSON-LD document (one node per subject) under :data:`CONTEXT`."""
    nodes: dict[str, dict] = {}
    for q in triples:
        node = nodes.setdefault(q.subject.value, {"@id": q.subject.value})
        if q.predicate.value == ontology.RDF + "type":
            node.setdefault("@type", []).append(_compact(q.object.value))
            continue
        key = _compact(q.predicate.value)
        coerce = _coerced(CONTEXT.get(key))
        o = q.object
        if isinstance(o, ox.NamedNode):
            value: object = o.value if coerce == "@id" else {"@id": o.value}
        elif o.datatype.value in (coerce, ontology.XSD + "string"):
            value = o.value
        elif o.language:
            value = {"@value": o.value, "@language": o.language}
        else:
            value = {"@value": o.value, "@type": _compact(o.datatype.value)}
        node.setdefault(key, []).append(value)
    graph = []
    for node in nodes.values():
        graph.append({k: (v[0] if isinstance(v, list) and len(v) == 1 else v) for k, v in node.items()})
    return {"@context": CONTEXT, "@graph": graph}


WGS84 = "http://www.opengis.net/def/crs/OGC/1.3/CRS84"  # RFC 7946's only CRS (lon, lat)


def _projector(mt: MapTransform | None, target: int | None, storey: str):
    """(storey xy (N, 2) -> output xy (N, 2), the coordinateFrame member) for one storey: WGS84
    when it is georeferenced, EPSG:``target`` when asked, else the storey frame itself."""
    if mt is None or mt.epsg is None:
        if target is not None:
            why = "has no map conversion" if mt is None else f"names a non-EPSG CRS ({mt.crs_name!r})"
            raise BimlocError(f"--crs EPSG:{target}: the model of storey {storey} {why}")
        note = (
            "the model is not georeferenced (no IfcMapConversion or ePSet_MapConversion)"
            if mt is None
            else f"the model's CRS {mt.crs_name!r} is not an EPSG code, so it cannot be projected"
        )
        return None, {"kind": "local", "units": "m", "note": f"storey frame coordinates: {note}"}
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError

    try:
        dest = CRS.from_epsg(target) if target is not None else CRS.from_user_input("OGC:CRS84")
        tr = Transformer.from_crs(CRS.from_epsg(mt.epsg), dest, always_xy=True)
    except CRSError as exc:
        raise BimlocError(f"cannot project EPSG:{mt.epsg} to EPSG:{target}: {exc}") from None

    def project(xy: np.ndarray) -> np.ndarray:
        return transform_points(tr, mt.apply(xy))

    frame = {
        "kind": "wgs84" if target is None else "projected",
        "crs": WGS84 if target is None else ontology.epsg_crs(target),
        "units": "degree" if target is None else "CRS units",
        "mapCrs": mt.target_crs,
    }
    return project, frame


def geojson(
    store: GraphStore, graphs: list[str], crs: int | None = None, progress: Progress | None = None
) -> dict[str, dict]:
    """One GeoJSON FeatureCollection per storey, by storey label. Coordinates are WGS84 longitude,
    latitude (RFC 7946, so no ``crs`` member) when the model is georeferenced, EPSG:``crs`` when
    given, else the storey's local frame in metres; the ``coordinateFrame`` foreign member says
    which, and names the storey CRS they came from."""
    import shapely

    from bimloc.query.map import storey_features

    out: dict[str, dict] = {}
    rows = [r for g in graphs for r in store.select(_STOREYS, {"g": ox.NamedNode(g)})]
    for i, r in enumerate(rows):
        if progress is not None:
            progress("geojson storeys", i, len(rows))
        storey = r["storey"].value
        label = r["label"].value if "label" in r else storey.rsplit("/", 1)[-1]
        storey_crs = r["crs"].value
        mt = map_transform(store, storey_crs)
        project, frame = _projector(mt, crs, label)
        frame["storeyCrs"] = storey_crs
        if mt is not None:
            frame["mapTransform"] = ontology.map_transform_iri(storey_crs)
        feats = storey_features(store, storey)
        out[label if label not in out else storey] = {
            "type": "FeatureCollection",
            "name": label,
            "coordinateFrame": frame,
            "storey": storey,
            "features": [
                {
                    "type": "Feature",
                    "id": f.iri,
                    "geometry": json.loads(
                        shapely.to_geojson(
                            f.geometry if project is None else shapely.transform(f.geometry, project)
                        )
                    ),
                    "properties": {
                        "kind": f.kind,
                        "globalId": f.global_id,
                        "ifcClass": f.ifc_class,
                        "element": f.element,
                        "elements": list(f.elements),
                        "perceivable": f.perceivable,
                        "glass": f.glass,
                    },
                }
                for f in sorted(feats, key=lambda f: f.iri)
            ],
        }
    return out


def nav2(
    location: str,
    out: Path,
    model: str | None = None,
    storey: str | None = None,
    resolution: float = 0.05,
    progress: Progress | None = None,
) -> list[Path]:
    """One Nav2 map_server YAML + PGM per storey (or only ``storey``) in ``out``: the perceivable
    geometry rasterised by :func:`bimloc.query.occupancy.rasterise`, in the storey frame."""
    from bimloc.query.map import resolve_storey, storey_features
    from bimloc.query.occupancy import rasterise, write_nav2

    with opened(location, read_only=True) as store:
        if storey is not None:
            iri = resolve_storey(store, storey)
            storeys = [(storey, iri)]
        else:
            storeys = []
            for g in map_graphs(store, model):
                rows = store.select(_STOREYS, {"g": ox.NamedNode(g)})
                storeys += [
                    (r["label"].value if "label" in r else r["storey"].value, r["storey"].value) for r in rows
                ]
        written, names = [], set()
        for i, (label, iri) in enumerate(storeys):
            if progress is not None:
                progress("nav2 storeys", i, len(storeys))
            feats = storey_features(store, iri)
            if storey is None and not any(
                f.perceivable and f.kind != "corner" and not f.glass for f in feats
            ):
                continue  # a storey without walls (a roof level, a site) has no map to navigate
            name = ontology.slug(label) if ontology.slug(label) not in names else ontology.slug(iri)
            names.add(name)
            written.append(write_nav2(rasterise(feats, resolution), out, name))
        return written


def parse_crs(text: str | None) -> int | None:
    """The EPSG code of a ``--crs`` value (``EPSG:25832``), or None."""
    if text is None:
        return None
    code = epsg_code(text)
    if code is None:
        raise BimlocError(f"--crs {text!r}: give an EPSG code, e.g. EPSG:25832")
    return code


def export(
    location: str,
    fmt: str,
    model: str | None = None,
    crs: int | None = None,
    progress: Progress | None = None,
) -> bytes | dict[str, dict]:
    """The map serialised as ``fmt``; for geojson, FeatureCollections by storey (``crs``: an
    EPSG code to project to instead of WGS84)."""
    if crs is not None and fmt != "geojson":
        raise BimlocError(f"--crs applies to --format geojson, not {fmt}")
    if fmt not in FORMATS or fmt == "nav2":
        raise BimlocError(
            f"unknown export format {fmt!r} (choose from {', '.join(FORMATS[:-1])}; nav2: see nav2())"
        )
    with opened(location, read_only=True) as store:
        graphs = map_graphs(store, model)
        if fmt == "geojson":
            return geojson(store, graphs, crs, progress)
        qs = quads(store, graphs)
        if fmt == "nq":
            return ox.serialize(qs, format=ox.RdfFormat.N_QUADS) or b""
        if fmt == "ttl":
            triples = sorted((ox.Triple(q.subject, q.predicate, q.object) for q in qs), key=str)  # by subject
            return ox.serialize(triples, format=ox.RdfFormat.TURTLE, prefixes=dict(ontology.PREFIXES)) or b""
        return json.dumps(jsonld(qs), indent=1, ensure_ascii=False).encode()


def _frames_note(collections: dict[str, dict]) -> str:
    kinds = {fc["coordinateFrame"]["kind"] for fc in collections.values()}
    if kinds == {"wgs84"}:
        return "WGS84 longitude/latitude (RFC 7946), from the model's map conversion"
    if kinds == {"projected"}:
        return f"projected to {next(iter(collections.values()))['coordinateFrame']['crs']}"
    if kinds == {"local"}:
        return "local storey-frame metres: the model is not georeferenced (not WGS84)"
    return "mixed: see each collection's coordinateFrame"


def _write_geojson(collections: dict[str, dict], out: Path | None) -> None:
    typer.echo(f"geojson coordinates: {_frames_note(collections)}", err=True)
    if out is None or out.suffix.lower() in (".geojson", ".json"):
        if len(collections) != 1:
            raise BimlocError(
                f"the map has {len(collections)} storeys, one FeatureCollection each: pass -o DIRECTORY",
                out,
            )
        text = json.dumps(next(iter(collections.values())), indent=1, ensure_ascii=False)
        if out is None:
            typer.echo(text)
        else:
            write_atomic(out, text)
        return
    for label, fc in collections.items():
        write_atomic(out / f"{ontology.slug(label)}.geojson", json.dumps(fc, indent=1, ensure_ascii=False))
    typer.echo(f"{out}: {len(collections)} storeys ({', '.join(sorted(collections))})", err=True)


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export_cmd(
        store: Annotated[str, typer.Option("--store", help="store directory or SPARQL endpoint URL")],
        fmt: Annotated[
            str, typer.Option("--format", "-f", help="jsonld | ttl | nq | geojson | nav2")
        ] = "jsonld",
        model: Annotated[str | None, typer.Option("--model", help="one model's map (default: all)")] = None,
        output: Annotated[
            Path | None,
            typer.Option(
                "-o", "--output", help="file (geojson: directory for several storeys; nav2: directory)"
            ),
        ] = None,
        storey: Annotated[str | None, typer.Option(help="nav2: only this storey (name or IRI)")] = None,
        resolution: Annotated[float, typer.Option(help="nav2: cell size, m")] = 0.05,
        crs: Annotated[
            str | None,
            typer.Option("--crs", help="geojson: project to EPSG:N instead of WGS84 (georeferenced models)"),
        ] = None,
    ) -> None:
        """Write the robot map as JSON-LD (the paper's property graph), Turtle, N-Quads, GeoJSON,
        or Nav2 map_server maps (YAML + PGM per storey, perceivable geometry)."""
        if fmt == "nav2":
            if output is None:
                raise BimlocError("--format nav2 writes a YAML + PGM per storey: pass -o DIRECTORY")
            with bars() as progress:
                maps = nav2(store, output, model, storey, resolution, progress)
            if not maps:
                raise BimlocError("no storey has perceivable walls or columns to rasterise", store)
            typer.echo(f"{output}: {len(maps)} Nav2 maps ({', '.join(m.stem for m in maps)})", err=True)
            return
        if storey is not None:
            raise BimlocError(f"--storey applies to --format nav2, not {fmt} (which writes every storey)")
        with bars() as progress:
            result = export(store, fmt, model, parse_crs(crs), progress)
        if isinstance(result, dict):
            _write_geojson(result, output)
        elif output is None:
            typer.echo(result.decode())
        else:
            write_atomic(output, result)
