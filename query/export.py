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

import pyoxigraph as ox
import typer

from bimloc import ontology
from bimloc.core.errors import BimlocError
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


def geojson(store: GraphStore, graphs: list[str]) -> dict[str, dict]:
    """One GeoJSON FeatureCollection per storey, by storey label (coordinates: the storey's local
    frame in metres, not WGS84; the CRS IRI is in the ``crs`` member)."""
    import shapely

    from bimloc.query.map import storey_features

    out: dict[str, dict] = {}
    for g in graphs:
        rows = store.select(_STOREYS, {"g": ox.NamedNode(g)})
        for r in rows:
            storey = r["storey"].value
            label = r["label"].value if "label" in r else storey.rsplit("/", 1)[-1]
            feats = storey_features(store, storey)
            out[label if label not in out else storey] = {
                "type": "FeatureCollection",
                "name": label,
                "crs": {"type": "name", "properties": {"name": r["crs"].value}},
                "storey": storey,
                "features": [
                    {
                        "type": "Feature",
                        "id": f.iri,
                        "geometry": json.loads(shapely.to_geojson(f.geometry)),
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
    location: str, out: Path, model: str | None = None, storey: str | None = None, resolution: float = 0.05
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
        for label, iri in storeys:
            feats = storey_features(store, iri)
            if storey is None and not any(
                f.perceivable and f.kind != "corner" and not f.glass for f in feats
            ):
                continue  # a storey without walls (a roof level, a site) has no map to navigate
            name = ontology.slug(label) if ontology.slug(label) not in names else ontology.slug(iri)
            names.add(name)
            written.append(write_nav2(rasterise(feats, resolution), out, name))
        return written


def export(location: str, fmt: str, model: str | None = None) -> bytes | dict[str, dict]:
    """The map serialised as ``fmt``; for geojson, FeatureCollections by storey."""
    if fmt not in FORMATS or fmt == "nav2":
        raise BimlocError(
            f"unknown export format {fmt!r} (choose from {', '.join(FORMATS[:-1])}; nav2: see nav2())"
        )
    with opened(location, read_only=True) as store:
        graphs = map_graphs(store, model)
        if fmt == "geojson":
            return geojson(store, graphs)
        qs = quads(store, graphs)
        if fmt == "nq":
            return ox.serialize(qs, format=ox.RdfFormat.N_QUADS) or b""
        if fmt == "ttl":
            triples = sorted((ox.Triple(q.subject, q.predicate, q.object) for q in qs), key=str)  # by subject
            return ox.serialize(triples, format=ox.RdfFormat.TURTLE, prefixes=dict(ontology.PREFIXES)) or b""
        return json.dumps(jsonld(qs), indent=1, ensure_ascii=False).encode()


def _write_geojson(collections: dict[str, dict], out: Path | None) -> None:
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
            out.write_text(text)
        return
    out.mkdir(parents=True, exist_ok=True)
    for label, fc in collections.items():
        (out / f"{ontology.slug(label)}.geojson").write_text(json.dumps(fc, indent=1, ensure_ascii=False))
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
    ) -> None:
        """Write the robot map as JSON-LD (the paper's property graph), Turtle, N-Quads, GeoJSON,
        or Nav2 map_server maps (YAML + PGM per storey, perceivable geometry)."""
        if fmt == "nav2":
            if output is None:
                raise BimlocError("--format nav2 writes a YAML + PGM per storey: pass -o DIRECTORY")
            maps = nav2(store, output, model, storey, resolution)
            if not maps:
                raise BimlocError("no storey has perceivable walls or columns to rasterise", store)
            typer.echo(f"{output}: {len(maps)} Nav2 maps ({', '.join(m.stem for m in maps)})", err=True)
            return
        result = export(store, fmt, model)
        if isinstance(result, dict):
            _write_geojson(result, output)
        elif output is None:
            typer.echo(result.decode())
        else:
            output.write_bytes(result)
