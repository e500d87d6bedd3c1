"""Seeded drives as mean as real ones, for benchmarks and tests: one call gives a bag, its ground
truth and the as-built truth in the validation drives' schema, cached under ``out/drives``.

    from bimloc.sim.scenarios import seeded_drive
    bag, truth, perturbations = seeded_drive("office_a", "Level 1", seed=3)

Each seed draws its own drive: a random route of at least ``length`` metres through the free
space (through doors, in-place U-turns where it turns back), random walls displaced up to
``max_offset`` (one of them one side of a two-walled corridor, displaced beyond the localizer's
0.25 m association gate; another with a glass inner wall facing it, the storey behind it), odometry drifting about 10 % of
the distance (scale, rotation scale, heading bias, slip on the spot), scanner dropouts (+inf)
and NaNs at real scanners' rates, range-proportional noise, clutter, and people on their own
routes. The parameters are drawn from the seed, not fitted to any recorded drive.

The cache key is what the simulator reads: every parameter, a digest of the storey's map
features (every field, the geometry exactly) and a hash of the simulator's code (sim/, core/).
So a change to the simulator makes new drives instead of serving stale ones, while a change to
the map builder or the query layer that leaves the features as they were keeps them. The
digest is memoised per model file (path, size, mtime) and the code that builds the map (core/,
ingest/, ontology/, query/), so a hit costs no map build, and a change there costs one map
build (seconds), not a new drive (minutes). An entry is written to a temporary folder and
renamed into place: it is either complete or absent.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from bimloc.core import se2
from bimloc.core.errors import BimlocError
from bimloc.core.files import write_atomic
from bimloc.query.features import MapFeature
from bimloc.sim.config import LidarConfig, OdometryConfig, SimConfig, TrajectoryConfig, WorldConfig

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE_IFC = ROOT / "examples" / "building.ifc"
SHARED_IFC = ROOT.parent / "shared" / "data" / "ifc"
MODELS = {  # short names for the models benchmarks drive through
    "example": EXAMPLE_IFC,
    "office_a": SHARED_IFC / "Office_A_20110811.ifc",
    "duplex": SHARED_IFC / "duplex.ifc",
}
SIM_CODE = ("sim", "core")  # what makes a drive from the features
MAP_CODE = ("core", "ingest", "ontology", "query")  # what makes the features from the model file
FORMAT = "bimloc-seeded-drive"


class Drive(NamedTuple):
    """The files of one seeded drive (unpacks as ``bag, truth, perturbations``)."""

    bag: Path  # ROS1 bag: /scan, /odom, /tf_static
    truth: Path  # TUM: base_link in the storey frame at the odometry rate
    perturbations: Path  # JSON: the as-built truth by GlobalId + the run's description


@dataclass(frozen=True)
class DriveSpec:
    """What a seeded drive is made of; ``config(seed)`` turns it into the simulator's config."""

    length: float = 110.0  # m, at least
    displaced: int = 2  # random walls displaced (``displaced_range``), besides the paired ones
    max_offset: float = 0.5  # m
    corridor: int = 1  # one side of a two-walled corridor, displaced beyond the gate
    glass_opposite: int = 1  # a displaced wall with a glass wall facing it
    dark: int = 1  # walls where 30 % of the beams return nothing (dark or shiny), as modelled
    uturns: int = 2
    clutter: int = 4
    people: int = 2
    drift: float = 0.10  # odometry's typical end error as a fraction of the distance
    dropout: float = 0.01  # +inf per beam
    nan: float = 0.002  # NaN per beam

    def config(self, seed: int) -> SimConfig:
        """The simulator's config for ``seed``: the odometry's errors (signs and sizes) are drawn
        from the seed; scale error and heading bias are then scaled together so the odometry
        ends ``drift`` times the distance off (``OdometryConfig.drift``)."""
        rng = np.random.default_rng([seed, 0x5EED])
        sign = lambda: float(rng.choice([-1.0, 1.0]))  # noqa: E731
        odo = OdometryConfig(
            scale_error=sign() * rng.uniform(0.02, 0.04),
            yaw_scale_error=sign() * rng.uniform(0.015, 0.02),
            heading_bias=sign() * rng.uniform(0.002, 0.004),  # rad per metre
            drift=self.drift,
            sigma_xy=0.01,
            sigma_yaw=0.005,
            sigma_yaw_turn=0.01,
            turn_slip=rng.uniform(0.005, 0.03),
        )
        return SimConfig(
            trajectory=TrajectoryConfig(mode="route", length=self.length, uturns=self.uturns),
            # the paper's 1.5 cm, growing with range as the UTM-30LX's accuracy does (+-30 mm to
            # 10 m, +-50 mm to 30 m: about 0.05 % of the range in sigma)
            # swept like a UTM-30LX: 25 ms a turn in 1,440 steps, so a scan taken while turning
            # on the spot is sheared
            lidar=LidarConfig(
                noise_sigma=0.015,
                noise_range=0.0005,
                dropout_prob=self.dropout,
                nan_prob=self.nan,
                time_increment=0.025 / 1440,
            ),
            odometry=odo,
            world=WorldConfig(
                displaced_random=self.displaced,
                displaced_range=(0.1, self.max_offset),
                displaced_corridor=self.corridor,
                corridor_range=(min(0.26, self.max_offset), self.max_offset),
                glass_opposite=self.glass_opposite,
                dark_walls=self.dark,
                clutter=self.clutter,
                people=self.people,
                people_paths="own",
            ),
            seed=seed,
        )


def model_path(model: str | Path) -> Path:
    """A short name of :data:`MODELS` or an IFC file; the example building is generated if absent."""
    p = MODELS.get(str(model), Path(model))
    if p == EXAMPLE_IFC and not p.exists():
        subprocess.run([sys.executable, str(ROOT / "examples" / "building.py"), "-o", str(p)], check=True)
    if not p.is_file():
        raise BimlocError("no IFC model here (a path, or one of: " + ", ".join(MODELS) + ")", p)
    return p


def storey_map(ifc: Path, storey: str) -> list[MapFeature]:
    """The storey's map features (name or IRI) through the map builder and the map query, in
    memory: what ``bimloc ingest`` + ``bimloc.query.map.storey_features`` give."""
    from bimloc import ontology
    from bimloc.ingest import robotmap
    from bimloc.ingest.reader import open_ifc
    from bimloc.query.map import storey_features
    from bimloc.query.store import EmbeddedStore

    mid = ontology.slug(ifc.stem)
    store = EmbeddedStore(None)
    store.replace_graphs({ontology.map_graph(mid): robotmap.build_map(open_ifc(ifc), mid).ntriples})
    rows = store.select(
        ontology.sparql_prefixes() + "SELECT ?s ?n WHERE { ?s a bot:Storey OPTIONAL { ?s rdfs:label ?n } }"
    )
    names = {r["s"].value: (r["n"].value if r.get("n") is not None else "") for r in rows}
    hit = [s for s, n in names.items() if storey in (s, n)]
    if not hit:
        raise BimlocError(
            f"no storey {storey!r} (storeys: {', '.join(sorted(filter(None, names.values())))})", ifc
        )
    return storey_features(store, hit[0])


def code_hash(folders: tuple[str, ...]) -> str:
    """Hash of the Python source under ``folders`` (of the checkout)."""
    h = hashlib.sha256()
    for rel in folders:
        p = ROOT / rel
        for f in sorted(p.rglob("*.py")) if p.is_dir() else [p]:
            h.update(f.relative_to(ROOT).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def features_digest(features: list[MapFeature]) -> str:
    """Hash of the features as the simulator gets them: every field, the geometry as WKB."""
    import shapely

    from bimloc.query.features import to_json

    h = hashlib.sha256()
    for f in features:
        d = to_json(f)
        d["wkt"] = shapely.to_wkb(f.geometry, hex=True)
        h.update(json.dumps(d, sort_keys=True).encode() + b"\n")
    return h.hexdigest()[:16]


def _digest(value: object) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()[:12]


def map_digest(ifc: Path, storey: str, root: Path) -> tuple[str, list[MapFeature] | None]:
    """:func:`features_digest` of the storey's map, memoised under ``root/.maps`` per model file
    and :data:`MAP_CODE`; with the features when they had to be built for it, else None."""
    st = ifc.stat()
    ident = {
        "model": str(ifc.resolve()),
        "size": st.st_size,
        "mtime_ns": st.st_mtime_ns,
        "storey": storey,
        "code": code_hash(MAP_CODE),
    }
    memo = root / ".maps" / f"{_digest(ident)}.txt"
    if memo.is_file():
        return memo.read_text().strip(), None
    features = storey_map(ifc, storey)
    digest = features_digest(features)
    write_atomic(memo, digest + "\n")
    return digest, features


def cache_key(features: str, model: str, storey: str, seed: int, spec: DriveSpec) -> str:
    """The drive's key from what the simulator reads: the :func:`features_digest`, the seed, the
    spec and :data:`SIM_CODE` (the model's name and the storey are written into the drive)."""
    ident = {
        "features": features,
        "model": model,
        "storey": storey,
        "seed": seed,
        "spec": spec.__dict__,
        "code": code_hash(SIM_CODE),
    }
    return _digest(ident)


def drive_summary(run, rng: np.random.Generator) -> dict[str, Any]:
    """Duration, length, scans, final and worst odometry drift, and an initial pose
    guess a few decimetres and degrees off the truth (an operator's click on the map)."""
    start = run.truth[0]
    every = slice(None, None, max(1, len(run.odom) // 2000))
    odo = np.array([se2.compose(start, se2.between(run.odom[0], p)) for p in run.odom[every]])
    odo_end = se2.compose(start, se2.between(run.odom[0], run.odom[-1]))
    # an operator's click on the map: 0.2-0.5 m off in any direction, up to 5 degrees
    off, towards = rng.uniform(0.2, 0.5), rng.uniform(-np.pi, np.pi)
    guess = start + np.array(
        [off * np.cos(towards), off * np.sin(towards), np.deg2rad(rng.uniform(-5.0, 5.0))]
    )
    return {
        "duration_s": float(run.times[-1] - run.times[0]),
        "path_length_m": float(run.motion.length),
        "scans": len(run.scan_times),
        "odometry_drift_final_m": float(np.hypot(*(odo_end[:2] - run.truth[-1, :2]))),
        "odometry_drift_max_m": float(np.hypot(*(odo[:, :2] - run.truth[every, :2]).T).max()),
        "initial_pose_guess": [float(v) for v in guess],
    }


def seeded_drive(
    model: str | Path,
    storey: str,
    seed: int,
    spec: DriveSpec | None = None,
    cache: str | Path | None = None,
    **changes: Any,
) -> Drive:
    """The seeded drive through ``storey`` of ``model`` (a name of :data:`MODELS` or an IFC
    path): generated once, then served from ``cache`` (default ``out/drives`` of the checkout,
    or ``$BIMLOC_DRIVES``). ``changes`` override fields of ``spec`` (e.g. ``length=60``)."""
    from bimloc.sim.bag import write_bag
    from bimloc.sim.scenario import simulate
    from bimloc.sim.truth import as_built_truth, describe, write_tum

    spec = replace(spec or DriveSpec(), **changes)
    ifc = model_path(model)
    root = Path(cache or os.environ.get("BIMLOC_DRIVES") or ROOT / "out" / "drives")
    slug = "".join(c if c.isalnum() else "_" for c in f"{ifc.stem}-{storey}")
    digest, features = map_digest(ifc, storey, root)
    entry = root / f"{slug}-s{seed}-{cache_key(digest, ifc.name, storey, seed, spec)}"
    drive = Drive(entry / "run.bag", entry / "truth.tum", entry / "truth.json")
    if drive.perturbations.is_file():
        return drive
    if features is None:
        features = storey_map(ifc, storey)
    run = simulate(features, spec.config(seed))
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{entry.name}.", dir=root))
    try:
        write_bag(run, tmp / "run.bag", "ros1")
        write_tum(run, tmp / "truth.tum")
        run_doc = describe(run)
        doc = {
            "format": FORMAT,
            "model": ifc.name,
            "storey": storey,
            **drive_summary(run, np.random.default_rng([seed, 0x6E55])),
            **as_built_truth(run),
            "turns_in_place": run_doc["turns_in_place"],
            "spec": spec.__dict__,
            "run": run_doc,
        }
        (tmp / "truth.json").write_text(json.dumps(doc, indent=1) + "\n")
        try:
            tmp.rename(entry)
        except OSError:  # another process made the same drive meanwhile: keep theirs
            if not drive.perturbations.is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return drive
