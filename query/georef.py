"""Where a storey frame is on the earth: the map transform ingest recorded on its CRS.

A storey's features are in its own frame (metres). A georeferenced model (``IfcMapConversion``
in IFC4 and later, ``ePSet_MapConversion`` in IFC2X3) also gives the similarity transform from
that frame to a projected map CRS; ingest composes it with the storey's placement chain and
writes it as a ``blc:MapTransform`` on the storey's CRS IRI (ARCHITECTURE.md, "Georeferencing").
This module is the read side, so the exporter (and anyone holding a WKT literal's CRS IRI) gets
map coordinates without reading the IFC again.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pyoxigraph as ox

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.query.store import GraphStore

if TYPE_CHECKING:
    from pyproj import Transformer

_EPSG_IRI = re.compile(r"^https?://www\.opengis\.net/def/crs/EPSG/0/(\d+)$")
_EPSG_NAME = re.compile(r"^\s*(?:urn:ogc:def:crs:)?EPSG:{1,2}(?:[\d.]*:)?(\d+)\s*$", re.IGNORECASE)


def epsg_code(name: str | None) -> int | None:
    """The EPSG code in an IFC CRS name (``EPSG:32631``, ``urn:ogc:def:crs:EPSG::32631``) or an
    OGC CRS IRI; None when it names no EPSG CRS."""
    if not name:
        return None
    m = _EPSG_IRI.match(name.strip()) or _EPSG_NAME.match(name)
    return int(m.group(1)) if m else None


@dataclass(frozen=True)
class MapTransform:
    """Storey frame (x, y, z metres) -> map CRS (easting, northing, height in map units).

    ``x_axis`` is the storey x axis in the map as a unit vector (a, b), so the transform is a
    rotation, a uniform ``scale`` (map units per metre) and a translation to ``origin``."""

    origin: tuple[float, float, float]  # map units: the storey frame's origin in the map CRS
    x_axis: tuple[float, float]  # unit vector (abscissa, ordinate)
    scale: float  # map units per storey metre
    crs_name: str  # as the IFC names it
    target_crs: str | None  # OGC CRS IRI, or None when the name is not an EPSG code
    source: str  # "IfcMapConversion" | "ePSet_MapConversion"
    derived_from: str  # ifcOWL IRI of the entity it was read from

    @property
    def epsg(self) -> int | None:
        """The EPSG code of the map CRS, or None when its name gives none."""
        return epsg_code(self.target_crs)

    def apply(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) storey-frame metres -> (N, 2) easting, northing in map units."""
        a, b = self.x_axis
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        e = self.origin[0] + self.scale * (a * p[:, 0] - b * p[:, 1])
        n = self.origin[1] + self.scale * (b * p[:, 0] + a * p[:, 1])
        return np.column_stack([e, n])

    def height(self, z: float) -> float:
        """Orthogonal height (map units) of ``z`` metres above the storey frame."""
        return self.origin[2] + self.scale * z

    @staticmethod
    def compose(
        world: np.ndarray,
        eastings: float,
        northings: float,
        height: float,
        x_axis: tuple[float, float],
        scale: float,
        **named: str | None,
    ) -> MapTransform:
        """The storey's transform from its 4x4 frame-to-world ``world`` matrix (metres) and the
        model's map conversion: (E, N, H) = (eastings, northings, height) + scale R(x_axis) w for
        world point w in metres (``scale``: map units per metre). Only the storey's rotation
        about z is kept: storeys are level."""
        a0, b0 = x_axis
        norm = math.hypot(a0, b0) or 1.0
        theta = math.atan2(b0 / norm, a0 / norm) + math.atan2(world[1, 0], world[0, 0])
        t = np.asarray(world, dtype=float)[:3, 3]
        c, s = a0 / norm, b0 / norm
        origin = (
            eastings + scale * (c * t[0] - s * t[1]),
            northings + scale * (s * t[0] + c * t[1]),
            height + scale * t[2],
        )
        return MapTransform(origin=origin, x_axis=(math.cos(theta), math.sin(theta)), scale=scale, **named)


_READ = (
    ontology.sparql_prefixes()
    + """SELECT * WHERE {
  ?crs blc:mapTransform ?t .
  ?t blc:originEasting ?e ; blc:originNorthing ?n ; blc:originHeight ?h ;
     blc:xAxisAbscissa ?a ; blc:xAxisOrdinate ?b ; blc:mapScale ?s ;
     blc:targetCrsName ?name ; blc:mapConversionSource ?src ; prov:wasDerivedFrom ?from .
  OPTIONAL { ?t blc:targetCrs ?target }
}"""
)


def map_transform(store: GraphStore, crs: str) -> MapTransform | None:
    """The map transform recorded for the storey CRS ``crs``, or None (not georeferenced)."""
    rows = store.select(_READ, {"crs": ox.NamedNode(crs)})
    if not rows:
        return None
    r = rows[0]
    f = {k: float(r[k].value) for k in ("e", "n", "h", "a", "b", "s")}
    return MapTransform(
        origin=(f["e"], f["n"], f["h"]),
        x_axis=(f["a"], f["b"]),
        scale=f["s"],
        crs_name=r["name"].value,
        target_crs=r["target"].value if "target" in r else None,
        source=r["src"].value,
        derived_from=r["from"].value,
    )


@dataclass(frozen=True)
class StoreyWorld:
    """Where a storey frame sits in the model's world (engineering) coordinates, metres."""

    origin: tuple[float, float, float]  # the frame origin; z is the storey elevation
    yaw: float  # rad: the frame's x axis from the world x axis, about z
    cut_height: float  # m above the frame: where the map was cut

    def to_world(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) storey-frame metres -> (N, 2) world x, y metres."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.column_stack(
            [self.origin[0] + c * p[:, 0] - s * p[:, 1], self.origin[1] + s * p[:, 0] + c * p[:, 1]]
        )


_WORLD = (
    ontology.sparql_prefixes()
    + """SELECT * WHERE {
  ?storey a bot:Storey .
  OPTIONAL { ?storey blc:elevation ?z } OPTIONAL { ?storey blc:cutHeight ?cut }
  OPTIONAL { ?storey blc:worldX ?x ; blc:worldY ?y ; blc:worldYaw ?yaw }
}"""
)


def storey_world(store: GraphStore, storey: str) -> tuple[StoreyWorld, bool]:
    """The storey frame in the world, and whether the map recorded it (a map ingested before
    ``blc:worldX`` existed has only the elevation: the frame is then taken as the world's)."""
    rows = store.select(_WORLD, {"storey": ox.NamedNode(storey)})
    if not rows:
        raise BimlocError(f"no storey {storey} in the store", store.location)
    r = rows[0]
    placed = "x" in r
    x, y, yaw = (float(r[k].value) for k in ("x", "y", "yaw")) if placed else (0.0, 0.0, 0.0)
    z = float(r["z"].value) if "z" in r else 0.0
    cut = float(r["cut"].value) if "cut" in r else 0.3  # the 2D LiDAR's default mounting height
    return StoreyWorld((x, y, z), yaw, cut), placed


def transform_points(tr: Transformer, xy: np.ndarray) -> np.ndarray:
    """``xy`` (N, 2) through the pyproj transformer ``tr``, as (N, 2) in its target CRS.

    ``Transformer.transform`` tries its one-point path first, which would take a size-1 array
    as a scalar (deprecated since NumPy 1.25, to become an error): one point goes in as two
    floats, more as arrays."""
    if len(xy) == 1:
        return np.array([tr.transform(float(xy[0, 0]), float(xy[0, 1]))])
    x, y = tr.transform(xy[:, 0], xy[:, 1])
    return np.column_stack([x, y])
