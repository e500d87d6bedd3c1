"""What the localizer's horizon keeps over a long drive: the entries of its per-name tables (map
points, wall faces, their cached priors) and their size, sampled along bimloc's own Office_A
Level 1 drive (seed 0, the speed benchmark's settings, ``--length`` m).

A long ``bimloc live`` run must not grow with the distance driven: what a table holds for a map
object that left the horizon (and the face memory) is never read again. The size is Python's
view (``sys.getsizeof`` through dicts, tuples, strings and arrays, each object once); the C++
side of the cached GTSAM factors is not in it, so the priors count for more than shown. The
localizer's own list of detections (every association of the run) is printed at the end.
Usage: ``.venv/bin/python benchmarks/horizon_memory.py [--length 1000] [--every 2000]``
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from _ingest import ingest
from localize_speed import OFFICE, map_source, office_drives

from bimloc.core.bag import BagReplay
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.horizon import Horizon
from bimloc.localizer.pipeline import Localizer
from bimloc.query.features import MapFeature
from bimloc.query.map import min_face_length
from bimloc.query.open import open_store
from bimloc.query.store import GraphStore

# the horizon's tables keyed by map point or wall face name
TABLES = (
    "landmarks",
    "points",
    "point_faces",
    "normals",
    "elements_of",
    "_seen_at",
    "_priors",
    "learnt",
    "estimates",
    "walls",
)


def deep_size(obj: object, seen: set[int]) -> int:
    """Bytes of ``obj`` and of what it holds (dicts, lists, tuples, sets, dataclasses; arrays
    with their data), each object counted once across calls sharing ``seen``. Map features are
    the map's (the map source holds them), so they are not counted."""
    if id(obj) in seen or isinstance(obj, MapFeature):
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return sys.getsizeof(obj) + (obj.nbytes if obj.base is not None else 0)
    size = sys.getsizeof(obj)
    if isinstance(obj, dict):
        size += sum(deep_size(k, seen) + deep_size(v, seen) for k, v in obj.items())
    elif isinstance(obj, list | tuple | set | frozenset):
        size += sum(deep_size(x, seen) for x in obj)
    elif dataclasses.is_dataclass(obj):
        size += sum(deep_size(getattr(obj, f.name), seen) for f in dataclasses.fields(obj))
    return size


def sample(h: Horizon) -> dict[str, tuple[int, int]]:
    """Table -> (entries, bytes), the keyframes themselves left out (the horizon bounds them)."""
    seen = {id(kf) for kf in h.frames}
    return {name: (len(getattr(h, name)), deep_size(getattr(h, name), seen)) for name in TABLES}


@contextlib.contextmanager
def own_drive(length: float) -> Iterator[tuple[GraphStore, str, Path, np.ndarray]]:
    """Office_A ingested into a temporary store and the own Level 1 seed-0 drive of ``length``
    m (its title printed): (store, storey IRI, bag, initial pose x y yaw)."""
    with tempfile.TemporaryDirectory() as tmp:
        err = ingest(OFFICE, Path(tmp) / "store")
        if err:
            raise SystemExit(f"ingest of {OFFICE} failed: {err}")
        gs = open_store(Path(tmp) / "store", read_only=True)
        try:
            title, st, bag, initial, _truth = office_drives(gs, Path(tmp), length, validation=False)[0]
            print(title)
            yield gs, st, bag, initial
        finally:
            gs.close()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=1000.0, help="Level 1 simulated drive (m)")
    ap.add_argument("--every", type=int, default=2000, help="scans between samples")
    args = ap.parse_args(argv)
    if not OFFICE.is_file():
        print(f"skipped: {OFFICE} not found (the shared data is absent)")
        return
    with own_drive(args.length) as (gs, st, bag, initial), BagReplay(bag) as b:
        loc = Localizer(map_source(gs, st), b.sensor, initial, min_face_length(gs, st), LocalizerConfig())
        c0 = time.process_time()
        rows, travel, last = [], 0.0, None
        for n, scan in enumerate(b.scans(), 1):
            loc.step(scan)
            if last is not None:
                travel += float(np.hypot(*(scan.odom[:2] - last[:2])))
            last = scan.odom
            if n % args.every == 0:
                rows.append((n, travel, len(loc.horizon.frames), sample(loc.horizon)))
        rows.append((n, travel, len(loc.horizon.frames), sample(loc.horizon)))
        cpu = time.process_time() - c0
        detections = (len(loc.detections), deep_size(loc.detections, set()))
    print(
        f"{'scans':>6s} {'m':>6s} {'kf':>3s} " + " ".join(f"{t:>14s}" for t in TABLES) + f" {'total kB':>9s}"
    )
    for n, m, k, s in rows:
        cells = " ".join(f"{e:6d}/{b / 1024:6.1f}k" for e, b in s.values())
        print(f"{n:6d} {m:6.0f} {k:3d} {cells} {sum(b for _, b in s.values()) / 1024:9.1f}")
    peak = max(sum(b for _, b in s.values()) for *_, s in rows)
    print(f"largest total {peak / 1024:.1f} kB; replay {cpu:.0f} s CPU")
    # beside it, what the localizer keeps for the run's outputs (plots, explanations)
    print(f"Localizer.detections at the end: {detections[0]} detections, {detections[1] / 2**20:.1f} MB")


if __name__ == "__main__":
    main()
