"""The robot's query (``bimloc.query.map.near``): p50/p95 latency embedded, over HTTP
(``bimloc serve``, ``/api/near``) and on Apache Jena Fuseki GeoSPARQL with the same data, in
one run, on the Office_A model and on a synthetic campus of ~100,000 features.

    .venv/bin/python benchmarks/query.py [--features 100000] [--n 400] [--no-fuseki] [--before REV]

Targets: embedded p50 <= 1 ms on Office_A and <= 2 ms at 100k features; HTTP >= 10x faster than
Fuseki. Baselines measured here in the same run: the same question as a plain SPARQL FILTER on
``geof:distance`` (the Python function on every geometry), embedded; and Fuseki answering it
with its own GeoSPARQL (``uom:degree``: on a local CRS Fuseki's metre distance is unbound, its
degree distance is the Cartesian one).

The endpoint's isolation (query workers, network block; SECURITY.md) is priced on the first
data set by ``_endpoint_cost``: p50 and server CPU per request of ``/api/near`` and of a small
SELECT, this tree against the tree of ``--before`` (in-process queries), both run now.
"""

from __future__ import annotations

import argparse
import contextlib
import random
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pyoxigraph as ox

from bimloc import ontology
from bimloc.query.geosparql import GeoSparqlStore
from bimloc.query.index import map_index
from bimloc.query.map import near
from bimloc.query.store import EmbeddedStore

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_campus import campus

OFFICE_A = Path(__file__).resolve().parents[2] / "shared" / "data" / "ifc" / "Office_A_20110811.ifc"
RADIUS = 6.0
# The same question for engines without bimloc's index: perceivable features of a storey within
# r of a point, with the attributes near() returns.
FILTER_QUERY = (
    ontology.sparql_prefixes()
    + """
SELECT ?f ?kind ?wkt ?el ?gid ?cls WHERE {
  ?f blc:inStorey ?storey ; blc:perceivable_by ?sensor ; a ?kind ; blc:represents ?el ;
     geo:hasGeometry/geo:asWKT ?wkt .
  VALUES ?kind { blc:WallFaceFeature blc:CornerFeature blc:ColumnFeature }
  ?el blc:globalId ?gid ; blc:ifcClass ?cls .
  FILTER(geof:distance(?wkt, ?pt, UNIT) <= ?r)
}"""
)


@dataclass
class Dataset:
    name: str
    store_dir: Path
    storeys: list[str]
    poses: list[tuple[str, float, float]]
    note: str = ""


def stats(samples: list[float]) -> tuple[float, float]:
    s = sorted(samples)
    return statistics.median(s) * 1e3, s[min(len(s) - 1, int(0.95 * len(s)))] * 1e3


def timed(
    fn: Callable[[str, float, float], object], poses: list[tuple[str, float, float]]
) -> tuple[float, float]:
    fn(*poses[0])  # warm: index build, connection
    out = []
    for p in poses:
        t = time.perf_counter()
        fn(*p)
        out.append(time.perf_counter() - t)
    return stats(out)


def poses_for(
    store: EmbeddedStore, storeys: list[str], n: int, seed: int = 0
) -> list[tuple[str, float, float]]:
    """Random robot positions inside each storey's map extent."""
    rng = random.Random(seed)
    idx = map_index(store)
    boxes = {}
    for s in storeys:
        feats = idx.storey(s).features
        if feats:
            xs = [c for f in feats for c in (f.geometry.bounds[0], f.geometry.bounds[2])]
            ys = [c for f in feats for c in (f.geometry.bounds[1], f.geometry.bounds[3])]
            boxes[s] = (min(xs), min(ys), max(xs), max(ys))
    keys = sorted(boxes)
    out = []
    for _ in range(n):
        s = rng.choice(keys)
        x0, y0, x1, y1 = boxes[s]
        out.append((s, rng.uniform(x0, x1), rng.uniform(y0, y1)))
    return out


def office_a(root: Path, n: int) -> Dataset | None:
    if not OFFICE_A.exists():
        print(f"Office_A skipped: {OFFICE_A} not found")
        return None
    try:
        from bimloc.ingest.pipeline import run_ingest
    except ImportError as exc:
        print(f"Office_A skipped: ingest not available ({exc})")
        return None
    t = time.perf_counter()
    res = run_ingest(OFFICE_A, root / "office", "office-a")
    print(
        f"Office_A ingested (ifcOWL + robot map) in {time.perf_counter() - t:.1f} s: {sum(res.triples.values())} triples"
    )
    s = EmbeddedStore(root / "office")
    storeys = sorted(map_index(s).storeys)
    poses = poses_for(s, storeys, n)
    s.close()
    return Dataset("Office_A", root / "office", storeys, poses)


def synthetic(root: Path, features: int, n: int) -> Dataset:
    t = time.perf_counter()
    c = campus(features)
    d = root / "campus"
    s = EmbeddedStore(d)
    subject = f"{ontology.BASE}model/campus"
    s.commit(
        subject, c.ntriples, f'<{subject}> <{ontology.COMPLETE}> "true"^^<{ontology.XSD}boolean> .\n'.encode()
    )
    s.close()
    rng = random.Random(0)
    poses = [(rng.choice(c.storeys), rng.uniform(0, c.extent), rng.uniform(0, c.extent)) for _ in range(n)]
    print(
        f"synthetic campus: {c.features} features on {len(c.storeys)} storeys, built in {time.perf_counter() - t:.1f} s"
    )
    return Dataset(f"campus {c.features // 1000}k", d, c.storeys, poses)


def embedded(ds: Dataset, reps_filter: int) -> dict[str, tuple[float, float]]:
    inner = EmbeddedStore(ds.store_dir)
    s, unindexed = GeoSparqlStore(inner), GeoSparqlStore(inner, rewrite=False)
    t = time.perf_counter()
    near(s, *ds.poses[0])
    build = time.perf_counter() - t
    out = {"embedded near()": timed(lambda st, x, y: near(s, st, x, y, RADIUS), ds.poses)}
    q = FILTER_QUERY.replace("UNIT", "uom:metre")

    def plain(st: str, x: float, y: float) -> object:
        b = {
            "storey": ox.NamedNode(st),
            "sensor": ox.NamedNode(ontology.LIDAR2D),
            "pt": ox.Literal(f"<{_crs(s, st)}> POINT ({x} {y})", datatype=ox.NamedNode(ontology.WKT_LITERAL)),
            "r": ox.Literal(str(RADIUS), datatype=ox.NamedNode(ontology.XSD + "double")),
        }
        text = q.replace("SELECT ?f", "SELECT ?storey ?sensor ?pt ?r ?f")
        return unindexed.select(text, b)

    out["embedded plain FILTER (baseline)"] = timed(plain, ds.poses[:reps_filter])
    print(f"  [{ds.name}] index build on first near(): {build * 1e3:.0f} ms")
    s.close()
    return out


_CRS: dict[str, str] = {}


def _crs(store, storey: str) -> str:
    if storey not in _CRS:
        rows = store.select(
            ontology.sparql_prefixes() + "SELECT ?storey ?c WHERE { ?storey blc:crs ?c }",
            {"storey": ox.NamedNode(storey)},
        )
        _CRS[storey] = rows[0]["c"].value
    return _CRS[storey]


@contextlib.contextmanager
def http(ds: Dataset) -> Iterator[str]:
    from _serve import serve

    with serve(ds.store_dir) as client:
        yield client.location.removesuffix("/sparql")


def over_http(ds: Dataset) -> dict[str, tuple[float, float]]:
    with http(ds) as base, httpx.Client(timeout=60) as c:

        def call(st: str, x: float, y: float) -> object:
            r = c.get(f"{base}/api/near", params={"storey": st, "x": x, "y": y, "radius": RADIUS})
            r.raise_for_status()
            return r.json()

        return {"HTTP /api/near (bimloc serve)": timed(call, ds.poses)}


def on_fuseki(ds: Dataset, reps: int) -> dict[str, tuple[float, float]]:
    from bimloc.query.fuseki import Fuseki, missing_tools
    from bimloc.query.remote import RemoteStore

    if missing_tools():
        print(f"  [{ds.name}] Fuseki skipped: {', '.join(missing_tools())} not on PATH")
        return {}
    src = EmbeddedStore(ds.store_dir, read_only=True)
    nq = ox.serialize(list(src.quads()), format=ox.RdfFormat.N_QUADS)
    with Fuseki() as f:
        r = RemoteStore(f.url, timeout_s=1200)
        t = time.perf_counter()
        r.load(nq, ox.RdfFormat.N_QUADS)
        print(f"  [{ds.name}] Fuseki load: {time.perf_counter() - t:.1f} s")
        q = FILTER_QUERY.replace("UNIT", "uom:degree")

        def geosparql(st: str, x: float, y: float) -> object:
            return r.select(
                q,
                {
                    "storey": ox.NamedNode(st),
                    "sensor": ox.NamedNode(ontology.LIDAR2D),
                    "pt": ox.Literal(
                        f"<{_crs(src, st)}> POINT ({x} {y})", datatype=ox.NamedNode(ontology.WKT_LITERAL)
                    ),
                    "r": ox.Literal(str(RADIUS), datatype=ox.NamedNode(ontology.XSD + "double")),
                },
            )

        st, x, y = ds.poses[1]
        got = {row["f"].value for row in geosparql(st, x, y)}
        want = {m.iri for m in near(src, st, x, y, RADIUS)}
        print(
            f"  [{ds.name}] Fuseki GeoSPARQL answer equals near(): {got == want} ({len(got)} vs {len(want)} features)"
        )
        out = {"Fuseki GeoSPARQL FILTER": timed(geosparql, ds.poses[:reps])}
        out["bimloc near() on Fuseki (client index)"] = timed(
            lambda s_, x_, y_: near(r, s_, x_, y_, RADIUS), ds.poses[:reps]
        )
        r.close()
    src.close()
    return out


def report(name: str, res: dict[str, tuple[float, float]]) -> None:
    print(f"\n== {name}: robot query, radius {RADIUS} m")
    for k, (p50, p95) in res.items():
        print(f"  {k:42s} p50 {p50:9.3f} ms   p95 {p95:9.3f} ms")
    emb = res.get("embedded near()")
    base = res.get("embedded plain FILTER (baseline)")
    if emb and base:
        print(f"  embedded: index path is {base[0] / emb[0]:.0f}x faster than the plain FILTER (p50)")
    h, fz = res.get("HTTP /api/near (bimloc serve)"), res.get("Fuseki GeoSPARQL FILTER")
    if h and fz:
        print(f"  HTTP vs Fuseki GeoSPARQL: {fz[0] / h[0]:.1f}x faster (p50; target >= 10x)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--features", type=int, default=100_000)
    ap.add_argument("--n", type=int, default=400, help="queries per embedded/HTTP measurement")
    ap.add_argument("--reps-slow", type=int, default=20, help="queries per baseline measurement")
    ap.add_argument("--no-fuseki", action="store_true")
    ap.add_argument("--no-office", action="store_true")
    ap.add_argument(
        "--fuseki-campus", action="store_true", help="also load the campus into Fuseki (minutes, 1g heap)"
    )
    ap.add_argument(
        "--before",
        default="8ae5634~1",
        help="commit whose endpoint is the per-request cost baseline (default: the last one with in-process queries)",
    )
    ap.add_argument("--no-before", action="store_true", help="skip the endpoint cost comparison")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bimloc-bench-") as tmp:
        root = Path(tmp)
        sets = [] if args.no_office else [office_a(root, args.n)]
        sets.append(synthetic(root, args.features, args.n))
        for ds in sets:
            if ds is None:
                continue
            res = embedded(ds, args.reps_slow)
            res |= over_http(ds)
            if args.no_fuseki or (ds.name.startswith("campus") and not args.fuseki_campus):
                print(f"  [{ds.name}] Fuseki skipped (--no-fuseki, or campus without --fuseki-campus)")
            else:
                try:
                    res |= on_fuseki(ds, args.reps_slow)
                except Exception as exc:  # the comparison must not hide the other figures
                    print(f"  [{ds.name}] Fuseki run failed: {exc}")
            report(ds.name, res)
        first = next((ds for ds in sets if ds is not None), None)
        if first is not None and not args.no_before:
            from _endpoint_cost import compare

            compare(first.store_dir, first.poses, RADIUS, args.n, args.before)
    return 0


if __name__ == "__main__":
    sys.exit(main())
