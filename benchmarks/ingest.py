"""Ingest benchmark: wall time and peak memory per model, each job in a fresh subprocess.

(a) IFC -> ifcOWL N-Triples file (IFCtoRDF's job), against IFCtoRDF's figures as GIVEN in
    ../shared/data/ifcowl/README.md (measured there, not in this run: there is no Java here);
    targets: >= 5x faster, <= 1/3 of its peak RSS.
(b) the full ``bimloc ingest`` into a fresh on-disk store, and the store write alone, beside
    pyoxigraph's own ``bulk_load`` of the same triples into a fresh on-disk store measured in
    this run (the floor); target: store write within 1.5x of the floor. Also a re-ingest of the
    unchanged file (the atomic diff path).

Run: ``.venv/bin/python benchmarks/ingest.py [MODEL ...]`` (names under ../shared/data/ifc).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "ifc"
MODELS = ["AC20-FZK-Haus", "House_Renga", "Office_A_20110811"]
IFCTORDF = {"AC20-FZK-Haus": (8.6, 915.0), "House_Renga": (6.0, 575.0), "Office_A_20110811": (5.8, 767.0)}

# Each job prints one JSON line: {"seconds": ..., "rss_mb": ..., ...}. Peak RSS is the child's
# own ru_maxrss (KiB on Linux), so every figure includes interpreter and library start-up.
_PRELUDE = """
import json, resource, sys, time
t0 = time.perf_counter()
"""
_END = """
out["seconds"] = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_SELF)
out["rss_mb"] = ru.ru_maxrss / 1024
out["cpu"] = ru.ru_utime + ru.ru_stime
print(json.dumps(out))
"""
JOBS = {
    "ifcowl": """
from bimloc.ingest.reader import open_ifc
from bimloc.ingest.ifcowl import convert_to_file
src, out_path = sys.argv[1], sys.argv[2]
out = {"bytes": convert_to_file(open_ifc(src), "http://example.org/inst/", out_path, source=src)}
""",
    "ingest": """
from pathlib import Path
from bimloc.ingest.pipeline import run_ingest
from bimloc.query.store import EmbeddedStore
commit, store_cpu = EmbeddedStore.commit, []
def timed(*a):
    c = time.process_time()
    try:
        return commit(*a)
    finally:
        store_cpu.append(time.process_time() - c)
EmbeddedStore.commit = timed
r = run_ingest(Path(sys.argv[1]), sys.argv[2])
out = {"triples": sum(r.triples.values()), "timings": r.timings, "path": r.path, "store_cpu": store_cpu[0]}
if len(sys.argv) > 3:  # dump what was written, for the floor job
    import pyoxigraph as ox
    st = EmbeddedStore(sys.argv[2], read_only=True)
    Path(sys.argv[3]).write_bytes(ox.serialize(list(st.quads()), format=ox.RdfFormat.N_QUADS))
""",
    "floor": """
import pyoxigraph as ox
data = open(sys.argv[1], "rb").read()
t0 = time.perf_counter()  # the floor is the load alone
c0 = time.process_time()
st = ox.Store(sys.argv[2])
st.bulk_load(data, format=ox.RdfFormat.N_QUADS)
st.flush()
out = {"quads": len(st), "load_cpu": time.process_time() - c0}
""",
}


def run(job: str, *args: str) -> dict:
    """Run a job in a fresh interpreter; ``process_s``/``process_cpu`` cover the whole child
    (interpreter start, imports, work), as IFCtoRDF's figures include the JVM start."""
    code = _PRELUDE + JOBS[job] + _END
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{job} {args}: failed\n{r.stderr}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    out["process_s"] = wall
    out["process_cpu"] = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return out


def main(models: list[str]) -> None:
    print("IFCtoRDF figures are the ones GIVEN in shared/data/ifcowl/README.md (not run here).\n")
    print("(a) covers the whole process (interpreter start, imports, open, convert, write), like")
    print("IFCtoRDF's JVM figures. Wall times suffer on a shared machine: CPU seconds (user+sys) beside.")
    print(
        f"{'model':<20} {'(a) ifcOWL s':>12} {'cpu s':>6} {'MB':>6} {'IFCtoRDF s/MB':>14}"
        f" {'speed-up wall/cpu':>18} {'mem ratio':>9}"
    )
    rows_b = []
    for name in models:
        src = DATA / f"{name}.ifc"
        if not src.is_file():
            print(f"{name:<20} (missing: {src})")
            continue
        with tempfile.TemporaryDirectory() as tmp:
            a = run("ifcowl", str(src), f"{tmp}/out.nt")
            j_s, j_mb = IFCTORDF.get(name, (float("nan"), float("nan")))
            print(
                f"{name:<20} {a['process_s']:>12.2f} {a['process_cpu']:>6.2f} {a['rss_mb']:>6.0f}"
                f" {j_s:>7.1f}/{j_mb:<6.0f} {j_s / a['process_s']:>8.1f}x /{j_s / a['process_cpu']:>6.1f}x"
                f" {a['rss_mb'] / j_mb:>9.2f}"
            )
            b = run("ingest", str(src), f"{tmp}/store", f"{tmp}/dump.nq")
            again = run("ingest", str(src), f"{tmp}/store")
            floor = run("floor", f"{tmp}/dump.nq", f"{tmp}/floor")
            rows_b.append((name, b, again, floor))
    print("\n(b) full ingest into a fresh on-disk store; floor = pyoxigraph bulk_load of the same quads")
    print(
        f"{'model':<20} {'quads':>8} {'total s':>8} {'MB':>6} {'open':>5} {'ifcOWL':>6} {'map':>6}"
        f" {'store':>6} {'floor':>6} {'ratio':>6} {'store cpu':>9} {'floor cpu':>9} {'ratio':>6}"
        f" {'re-ingest store s/cpu':>21}"
    )
    for name, b, again, floor in rows_b:
        t = b["timings"]
        print(
            f"{name:<20} {floor['quads']:>8} {b['seconds']:>8.2f} {b['rss_mb']:>6.0f} {t['open']:>5.2f}"
            f" {t['ifcowl']:>6.2f} {t['robot_map']:>6.2f} {t['store']:>6.2f} {floor['seconds']:>6.2f}"
            f" {t['store'] / floor['seconds']:>5.2f}x {b['store_cpu']:>9.2f} {floor['load_cpu']:>9.2f}"
            f" {b['store_cpu'] / floor['load_cpu']:>5.2f}x"
            f" {again['timings']['store']:>10.2f}/{again['store_cpu']:.2f}"
            f" ({again['store_cpu'] / floor['load_cpu']:.2f}x)"
        )
    print(
        "\nstore = the atomic write (first ingest: bulk_load + catalog marker; re-ingest: one diff"
        " update). 'map' is the robot map builder (meshing), which IFCtoRDF does not do."
    )


if __name__ == "__main__":
    from _cli import models

    main(models(__doc__, MODELS, "models under ../shared/data/ifc"))
