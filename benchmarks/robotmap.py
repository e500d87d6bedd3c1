"""Robot map benchmark: time of ``build_map`` per model, and what the meshing strategy costs.

For each model, in this run: (1) the whole map with the geometry iterator on 1 thread (the
default), (2) the same on 2 threads, (3) the baseline: ``ifcopenshell.geom.create_shape`` called
per element for the same elements (meshing only, the part that dominates). Wall and CPU seconds
are printed with the ratios to the baseline, and the load average, since the figures depend on
what else the machine runs. Also the SHACL validation time of the map.

Run: ``.venv/bin/python benchmarks/robotmap.py [MODEL ...]`` (names under ../shared/data/ifc;
``building`` is the example building).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "ifc"
MODELS = ["building", "AC20-FZK-Haus", "House_Renga", "Office_A_20110811", "UNTERAEGERI-A1"]


def path_of(name: str) -> Path:
    return ROOT / "examples" / "building.ifc" if name == "building" else DATA / f"{name}.ifc"


def timed(fn) -> tuple[float, float, object]:
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - w, time.process_time() - c, out


def baseline(f: object, elements: list[object]) -> int:
    import ifcopenshell.geom

    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    n = 0
    for e in elements:
        try:
            ifcopenshell.geom.create_shape(settings, e)
            n += 1
        except RuntimeError:
            pass
    return n


def main(names: list[str]) -> None:
    import ifcopenshell
    import ifcopenshell.util.unit

    from bimloc.ingest.robotmap import MapConfig, build_map
    from bimloc.ingest.robotmap.elements import select
    from bimloc.ingest.robotmap.rules import load_rules
    from bimloc.ontology.shacl import validate

    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(
        f"{'model':28} {'map 1 thr':>10} {'map 2 thr':>10} {'baseline':>10} {'1thr/base':>9} {'2thr/base':>9} {'shacl':>7}"
    )
    for name in names:
        f = ifcopenshell.open(str(path_of(name)))
        scale = ifcopenshell.util.unit.calculate_unit_scale(f)
        sources = [s for e in select(f, load_rules(), scale) for s in e.sources]
        w1, c1, result = timed(lambda f=f, n=name: build_map(f, n, config=MapConfig(threads=1)))
        w2, c2, _ = timed(lambda f=f, n=name: build_map(f, n, config=MapConfig(threads=2)))
        wb, cb, _ = timed(lambda f=f, s=sources: baseline(f, s))
        ws, _, _ = timed(lambda r=result: validate(r.ntriples))
        print(
            f"{name:28} {w1:7.2f} s  {w2:7.2f} s  {wb:7.2f} s  {w1 / wb:8.2f}x {w2 / wb:8.2f}x {ws:6.2f}s"
            f"   (cpu {c1:.1f} / {c2:.1f} / {cb:.1f} s; {result.summary['triples']} triples)"
        )


if __name__ == "__main__":
    from _cli import models

    main(models(__doc__, MODELS, "models under ../shared/data/ifc, or building (the example building)"))
