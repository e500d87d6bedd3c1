"""GeoSPARQL 1.0 compliance: run the GeoSPARQL Compliance Benchmark (Jovanovik et al. 2021) and
print passed/total per requirement and overall, scored strictly first, then leniently.

    .venv/bin/python benchmarks/geosparql_compliance.py [--embedded | --endpoint URL] [-v]

Default is HTTP: the dataset is loaded into a temporary store served by ``bimloc serve``
(falls back to the embedded store, saying so, where the server is not available). A query
passes when its result equals the expected ``.srx`` answer or one of its alternatives as a set
of solutions (:mod:`bimloc.query.geosparql.compare`). *Strict* (the figure to quote): numbers
to 1e-3 relative, other literals by lexical form with whitespace ignored (a geometry must be
written as the benchmark writes it), duplicates count. *Lenient*: numbers to 1e-4, geometries
equal as geometries in any serialisation, ``1``/``true`` alike, duplicates folded. Baseline measured on this machine: Jena
Fuseki 5.6.0 (GeoSPARQL module) 63/206.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import pyoxigraph as ox

from bimloc.query.geosparql.compare import Solution, read_srx, same_solutions, strict_solutions

BENCH = Path(__file__).resolve().parents[2] / "shared" / "data" / "geosparql-benchmark"
FUSEKI_BASELINE = 63


def requirement(query_file: Path) -> str:
    m = re.match(r"query-r(\d+)", query_file.stem)
    return f"R{int(m.group(1)):02d}" if m else "extra"


def answers(bench: Path, stem: str) -> list[Path]:
    d = bench / "gsb_answers"
    return sorted([d / f"{stem}.srx", *d.glob(f"{stem}-alternative-*.srx")], key=str)


def _load(store, bench: Path, entailment: bool = False) -> None:
    """The dataset into ``store``'s default graph, with RDFS entailment materialised if asked
    (bimloc reasons no RDFS on the fly; the queries marked ``# INFERENCE`` need it)."""
    from bimloc.query.geosparql.properties import rdfs_closure

    store.load((bench / "gsb_dataset" / "dataset.rdf").read_bytes(), ox.RdfFormat.RDF_XML)
    if entailment:
        rdfs_closure(store)


def load_embedded(bench: Path, entailment: bool = False, rewrite: bool = True):
    """An in-memory store with the dataset and bimloc's GeoSPARQL installed (``rewrite``:
    topology properties and index-backed filters, as ``bimloc serve`` runs)."""
    from bimloc.query.geosparql import GeoSparqlStore
    from bimloc.query.store import EmbeddedStore

    store = GeoSparqlStore(EmbeddedStore(None), rewrite=rewrite)
    _load(store, bench, entailment)
    return store


def run(store, query_file: Path) -> list[Solution] | bool | str:
    from bimloc.core.errors import BimlocError
    from bimloc.query.sparqltext import query_form

    try:
        text = query_file.read_text()
        form = query_form(text)
        if form == "ASK":
            return store.ask(text)
        if form == "SELECT":
            return store.select(text)
    except (BimlocError, OSError, ValueError) as exc:
        return f"error: {exc}"
    return "error: not a SELECT/ASK result"


def passes(got: list[Solution] | bool | str, bench: Path, stem: str, strict: bool) -> bool:
    """Whether ``got`` equals the expected answer or any listed alternative."""
    for a in answers(bench, stem):
        if not a.exists():
            continue
        _, want = read_srx(a)
        if isinstance(got, bool) or isinstance(want, bool):
            ok = got == want
        elif isinstance(got, list):
            ok = (strict_solutions if strict else same_solutions)(got, want)
        else:
            ok = False
        if ok:
            return True
    return False


def score(store, entailed, bench: Path, verbose: bool = False) -> dict[str, list[tuple[bool, bool]]]:
    """(strict, lenient) per query, by requirement. Queries marked ``# INFERENCE`` by the
    benchmark run on ``entailed``, the rest on ``store``."""
    per_req: dict[str, list[tuple[bool, bool]]] = defaultdict(list)
    for q in sorted((bench / "gsb_queries").glob("*.rq")):
        got = run(entailed if "# INFERENCE" in q.read_text() else store, q)
        strict, lenient = passes(got, bench, q.stem, True), passes(got, bench, q.stem, False)
        per_req[requirement(q)].append((strict, lenient))
        if verbose and not strict:
            print(f"  FAIL{'' if lenient else ' (lenient too)'} {q.stem}: {str(got)[:300]}")
    return per_req


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--embedded", action="store_true", help="query the in-process store")
    mode.add_argument("--endpoint", help="an already running SPARQL endpoint holding the dataset")
    ap.add_argument("--bench", type=Path, default=BENCH)
    ap.add_argument(
        "--no-rewrite",
        action="store_true",
        help="embedded: asserted topology triples only (requirements 4-6 expect that, 28-30 the rewrite)",
    )
    ap.add_argument("-v", "--verbose", action="store_true", help="print each failing query")
    args = ap.parse_args()
    if not args.bench.is_dir():
        print(f"skipped: benchmark data not found at {args.bench}")
        return 0
    with contextlib.ExitStack() as stack:
        if args.endpoint:
            from _serve import HttpStore

            store = entailed = HttpStore(args.endpoint)
            label = f"endpoint {args.endpoint} (its own entailment regime)"
        elif args.embedded:
            rw = not args.no_rewrite
            store, entailed = load_embedded(args.bench, rewrite=rw), load_embedded(args.bench, True, rw)
            label = "embedded store" + ("" if rw else " without the query rewrite")
        else:
            from _serve import serve, store_dir_from

            root = Path(stack.enter_context(tempfile.TemporaryDirectory()))
            plain = store_dir_from(lambda s: _load(s, args.bench), root, "plain")
            rdfs = store_dir_from(lambda s: _load(s, args.bench, True), root, "rdfs")
            store, entailed = stack.enter_context(serve(plain)), stack.enter_context(serve(rdfs))
            label = "bimloc serve over HTTP"
        t0 = time.perf_counter()
        per_req = score(store, entailed, args.bench, args.verbose)
        dt = time.perf_counter() - t0
    print(f"GeoSPARQL compliance benchmark, {label}: strict / lenient")
    for req in sorted(per_req):
        r = per_req[req]
        print(f"  {req:6s} {sum(s for s, _ in r):3d} / {sum(w for _, w in r):3d} of {len(r)}")
    core = [ok for req, rs in per_req.items() if req != "extra" for ok in rs]
    strict, lenient = sum(s for s, _ in core), sum(w for _, w in core)
    extra = per_req["extra"]
    print(
        f"overall strict: {strict}/{len(core)} requirement queries passed "
        f"(lenient: {lenient}/{len(core)}) in {dt:.1f} s; "
        f"extra examples {sum(s for s, _ in extra)}/{len(extra)} strict"
    )
    print(
        f"baseline Jena Fuseki 5.6.0 (lenient runner): {FUSEKI_BASELINE}/206 -> lenient ratio {lenient / FUSEKI_BASELINE:.2f}x"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
