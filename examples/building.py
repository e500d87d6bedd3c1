"""Generate the example office building (``examples/building.ifc``) with ifcopenshell's API.

A small two-storey office a robot can drive a ~89 m loop around: a 30 m x 20 m shell, an inner
block of eight rooms leaving a 2.5 m ring corridor, doors from the corridor into every room, a
glass curtain wall on the east side, and columns beside the corridor. The file is in millimetres
and the building is rotated and translated relative to the site, so every consumer has to resolve
the full placement chain and convert units: a map that works here does not assume a storey frame
equals the world frame. The layout (storey-frame coordinates) is documented in examples/README.md.

Output is deterministic: GlobalIds come from a seeded generator and the header timestamp is fixed.

    python examples/building.py [-o PATH]
"""

from __future__ import annotations

import argparse
import math
import random
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import ifcopenshell
import ifcopenshell.api.aggregate
import ifcopenshell.api.context
import ifcopenshell.api.feature
import ifcopenshell.api.geometry
import ifcopenshell.api.project
import ifcopenshell.api.root
import ifcopenshell.api.spatial
import ifcopenshell.api.unit
import ifcopenshell.guid
import numpy as np

SEED = 20260101
UNIT = 0.001  # file length unit: millimetres
# Georeferencing (IfcMapConversion): the site origin on the TU/e campus, Eindhoven, in UTM 31N
# (metres), and the model's x axis 15 degrees anticlockwise from grid east.
MAP_CRS = "EPSG:32631"
MAP_ORIGIN = (673022.224, 5702587.141, 17.0)  # Eastings, Northings, OrthogonalHeight (m)
MAP_X_AXIS_DEG = 15.0
BUILDING_ORIGIN = (120.0, 45.0, 0.0)  # metres, in the site frame
BUILDING_ROTATION_DEG = 30.0  # about z, relative to the site
STOREYS = (("Level 0", 0.0), ("Level 1", 3.5))
WALL_HEIGHT = 3.2
DOOR_HEIGHT = 2.1

OUTER_T = 0.3  # outer wall thickness
INNER_T = 0.2  # inner block wall thickness
PARTITION_T = 0.12
GLASS_T = 0.1
X0, X1, Y0, Y1 = 0.0, 30.0, 0.0, 20.0  # outer wall axes
IX0, IX1, IY0, IY1 = 2.75, 27.25, 2.75, 17.25  # inner block wall axes
SPINE_Y = 10.0
CROSS_X = (8.75, 14.75, 20.75)
CURTAIN_Y = (6.0, 14.0)  # the east side between these is glass


@dataclass
class WallSpec:
    """A wall by its axis (storey frame, metres); ``ext`` lengthens (or, negative, trims) the
    body beyond the axis ends, as authoring tools do at L- and T-joints."""

    name: str
    start: tuple[float, float]
    end: tuple[float, float]
    thickness: float
    ext: tuple[float, float] = (0.0, 0.0)
    ifc_class: str = "IfcWall"
    doors: list[tuple[float, float]] = field(default_factory=list)  # (distance along axis, width)

    @property
    def length(self) -> float:
        return math.dist(self.start, self.end)

    def at(self, s: float) -> tuple[float, float]:
        (x0, y0), (x1, y1) = self.start, self.end
        t = s / self.length
        return (x0 + t * (x1 - x0), y0 + t * (y1 - y0))


def layout() -> tuple[list[WallSpec], list[tuple[str, str, str, str]]]:
    """The walls of one storey and their path connections (relating, related, at, at)."""
    ho, hi, hp = OUTER_T / 2, INNER_T / 2, PARTITION_T / 2
    walls = [
        WallSpec("Outer S", (X0, Y0), (X1, Y0), OUTER_T, (ho, ho), doors=[(5.0, 1.0)]),
        WallSpec("Outer E1", (X1, Y0), (X1, CURTAIN_Y[0]), OUTER_T, (-ho, 0.0)),
        WallSpec("Curtain E", (X1, CURTAIN_Y[0]), (X1, CURTAIN_Y[1]), GLASS_T, ifc_class="IfcCurtainWall"),
        WallSpec("Outer E2", (X1, CURTAIN_Y[1]), (X1, Y1), OUTER_T, (0.0, -ho)),
        WallSpec("Outer N", (X1, Y1), (X0, Y1), OUTER_T, (ho, ho)),
        WallSpec("Outer W", (X0, Y1), (X0, Y0), OUTER_T, (-ho, -ho)),
        WallSpec("Inner S", (IX0, IY0), (IX1, IY0), INNER_T, (hi, hi)),
        WallSpec("Inner E", (IX1, IY0), (IX1, IY1), INNER_T, (-hi, -hi)),
        WallSpec("Inner N", (IX1, IY1), (IX0, IY1), INNER_T, (hi, hi)),
        WallSpec("Inner W", (IX0, IY1), (IX0, IY0), INNER_T, (-hi, -hi)),
        WallSpec("Spine", (IX0, SPINE_Y), (IX1, SPINE_Y), PARTITION_T, (-hi, -hi)),
    ]
    outer = ["Outer S", "Outer E1", "Curtain E", "Outer E2", "Outer N", "Outer W"]
    inner = ["Inner S", "Inner E", "Inner N", "Inner W"]
    conns = [
        (a, b, "ATEND", "ATSTART")
        for ring in (outer, inner)
        for a, b in zip(ring, ring[1:] + ring[:1], strict=True)
    ]
    conns += [("Inner W", "Spine", "ATPATH", "ATSTART"), ("Inner E", "Spine", "ATPATH", "ATEND")]
    rooms_x = (IX0, *CROSS_X, IX1)
    for i, x in enumerate(CROSS_X):
        walls.append(WallSpec(f"Partition S{i}", (x, IY0), (x, SPINE_Y), PARTITION_T, (-hi, -hp)))
        walls.append(WallSpec(f"Partition N{i}", (x, SPINE_Y), (x, IY1), PARTITION_T, (-hp, -hi)))
        conns += [
            ("Inner S", f"Partition S{i}", "ATPATH", "ATSTART"),
            ("Spine", f"Partition S{i}", "ATPATH", "ATEND"),
            ("Spine", f"Partition N{i}", "ATPATH", "ATSTART"),
            ("Inner N", f"Partition N{i}", "ATPATH", "ATEND"),
        ]
    by_name = {w.name: w for w in walls}
    for i in range(4):
        centre = (rooms_x[i] + rooms_x[i + 1]) / 2
        width = 0.9 if i % 2 == 0 else 1.0
        by_name["Inner S"].doors.append((centre - IX0, width))
        by_name["Inner N"].doors.append((IX1 - centre, width))
    return walls, conns


def rooms() -> list[tuple[str, list[tuple[float, float]]]]:
    """Room outlines (inner faces ignored: the axes bound the spaces, as a room plan would)."""
    xs = (IX0, *CROSS_X, IX1)
    out = []
    for row, (y0, y1) in (("S", (IY0, SPINE_Y)), ("N", (SPINE_Y, IY1))):
        for i in range(4):
            out.append((f"Room {row}{i + 1}", [(xs[i], y0), (xs[i + 1], y0), (xs[i + 1], y1), (xs[i], y1)]))
    return out


def frame(x: float, y: float, z: float, angle: float) -> np.ndarray:
    """A 4x4 rigid transform (metres): rotation ``angle`` (rad) about z, then translation."""
    c, s = math.cos(angle), math.sin(angle)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = (x, y, z)
    return m


class Builder:
    """Holds the file and its contexts while the storeys are filled."""

    def __init__(self) -> None:
        self.f = ifcopenshell.api.project.create_file(version="IFC4")
        self.project = self.create("IfcProject", "bimloc example office")
        length = ifcopenshell.api.unit.add_si_unit(self.f, unit_type="LENGTHUNIT", prefix="MILLI")
        area = ifcopenshell.api.unit.add_si_unit(self.f, unit_type="AREAUNIT")
        volume = ifcopenshell.api.unit.add_si_unit(self.f, unit_type="VOLUMEUNIT")
        angle = ifcopenshell.api.unit.add_si_unit(self.f, unit_type="PLANEANGLEUNIT")
        ifcopenshell.api.unit.assign_unit(self.f, units=[length, area, volume, angle])
        self.model = model = ifcopenshell.api.context.add_context(self.f, context_type="Model")
        self.body = ifcopenshell.api.context.add_context(
            self.f, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW", parent=model
        )
        self.axis = ifcopenshell.api.context.add_context(
            self.f, context_type="Model", context_identifier="Axis", target_view="GRAPH_VIEW", parent=model
        )
        self.site = self.create("IfcSite", "Site")
        self.building = self.create("IfcBuilding", "bimloc office")
        ifcopenshell.api.aggregate.assign_object(self.f, products=[self.site], relating_object=self.project)
        ifcopenshell.api.aggregate.assign_object(self.f, products=[self.building], relating_object=self.site)
        ifcopenshell.api.geometry.edit_object_placement(self.f, product=self.site)
        self.building_m = frame(*BUILDING_ORIGIN, math.radians(BUILDING_ROTATION_DEG))
        ifcopenshell.api.geometry.edit_object_placement(
            self.f, product=self.building, matrix=self.building_m.copy()
        )

    def create(
        self, ifc_class: str, name: str, predefined_type: str | None = None
    ) -> ifcopenshell.entity_instance:
        return ifcopenshell.api.root.create_entity(
            self.f, ifc_class=ifc_class, name=name, predefined_type=predefined_type
        )

    def place(self, product: ifcopenshell.entity_instance, world: np.ndarray) -> None:
        ifcopenshell.api.geometry.edit_object_placement(self.f, product=product, matrix=world.copy())

    def mm(self, v: float) -> float:
        return v / UNIT

    def polyline(self, pts: list[tuple[float, float]]) -> ifcopenshell.entity_instance:
        closed = [*pts, pts[0]]
        return self.f.createIfcPolyline(
            [self.f.createIfcCartesianPoint((self.mm(x), self.mm(y))) for x, y in closed]
        )

    def extrude(self, profile: ifcopenshell.entity_instance, depth: float) -> ifcopenshell.entity_instance:
        solid = self.f.createIfcExtrudedAreaSolid(
            profile,
            self.f.createIfcAxis2Placement3D(self.f.createIfcCartesianPoint((0.0, 0.0, 0.0))),
            self.f.createIfcDirection((0.0, 0.0, 1.0)),
            self.mm(depth),
        )
        return self.f.createIfcShapeRepresentation(self.body, "Body", "SweptSolid", [solid])

    # -- storey content ------------------------------------------------------------------------
    def storey(self, name: str, elevation: float) -> None:
        storey = self.create("IfcBuildingStorey", name)
        storey.Elevation = self.mm(elevation)
        ifcopenshell.api.aggregate.assign_object(self.f, products=[storey], relating_object=self.building)
        storey_m = self.building_m @ frame(0.0, 0.0, elevation, 0.0)
        self.place(storey, storey_m)
        specs, conns = layout()
        walls = {s.name: self.wall(storey, storey_m, s) for s in specs}
        for a, b, at_a, at_b in conns:
            ifcopenshell.api.geometry.connect_path(
                self.f,
                relating_element=walls[a],
                related_element=walls[b],
                relating_connection=at_a,
                related_connection=at_b,
            )
        self.columns(storey, storey_m)
        self.spaces(storey, storey_m, name, walls)

    def wall(
        self, storey: ifcopenshell.entity_instance, storey_m: np.ndarray, spec: WallSpec
    ) -> ifcopenshell.entity_instance:
        wall = self.create(spec.ifc_class, spec.name, "STANDARD" if spec.ifc_class == "IfcWall" else None)
        ifcopenshell.api.spatial.assign_container(self.f, products=[wall], relating_structure=storey)
        (x0, y0), (x1, y1) = spec.start, spec.end
        wall_m = storey_m @ frame(x0, y0, 0.0, math.atan2(y1 - y0, x1 - x0))
        self.place(wall, wall_m)
        ext_s, ext_e = spec.ext
        body = ifcopenshell.api.geometry.add_wall_representation(
            self.f,
            context=self.body,
            length=spec.length + ext_s + ext_e,
            height=WALL_HEIGHT,
            offset=-spec.thickness / 2,
            thickness=spec.thickness,
        )
        body.Items[0].Position.Location.Coordinates = (self.mm(-ext_s), self.mm(-spec.thickness / 2), 0.0)
        axis = ifcopenshell.api.geometry.add_axis_representation(
            self.f, context=self.axis, axis=((0.0, 0.0), (spec.length, 0.0))
        )
        ifcopenshell.api.geometry.assign_representation(self.f, product=wall, representation=axis)
        ifcopenshell.api.geometry.assign_representation(self.f, product=wall, representation=body)
        for i, (s, width) in enumerate(spec.doors):
            self.door(storey, wall, wall_m, spec, s, width, f"{spec.name} door {i + 1}")
        return wall

    def door(
        self,
        storey: ifcopenshell.entity_instance,
        wall: ifcopenshell.entity_instance,
        wall_m: np.ndarray,
        spec: WallSpec,
        s: float,
        width: float,
        name: str,
    ) -> None:
        opening = self.create("IfcOpeningElement", f"{name} opening", "OPENING")
        depth = spec.thickness + 0.1
        rep = ifcopenshell.api.geometry.add_wall_representation(
            self.f,
            context=self.body,
            length=width,
            height=DOOR_HEIGHT,
            thickness=depth,
        )
        ifcopenshell.api.geometry.assign_representation(self.f, product=opening, representation=rep)
        ifcopenshell.api.feature.add_feature(self.f, feature=opening, element=wall)
        corner = wall_m @ frame(s - width / 2, -depth / 2, 0.0, 0.0)
        self.place(opening, corner)
        door = self.create("IfcDoor", name, "DOOR")
        door.OverallWidth, door.OverallHeight = self.mm(width), self.mm(DOOR_HEIGHT)
        ifcopenshell.api.spatial.assign_container(self.f, products=[door], relating_structure=storey)
        ifcopenshell.api.feature.add_filling(self.f, opening=opening, element=door)
        self.place(door, wall_m @ frame(s - width / 2, -spec.thickness / 2, 0.0, 0.0))
        door_rep = ifcopenshell.api.geometry.add_door_representation(
            self.f,
            context=self.body,
            overall_height=self.mm(DOOR_HEIGHT),
            overall_width=self.mm(width),
            lining_properties={"LiningDepth": self.mm(spec.thickness)},
            unit_scale=UNIT,
        )
        if door_rep is not None:
            ifcopenshell.api.geometry.assign_representation(self.f, product=door, representation=door_rep)

    def columns(self, storey: ifcopenshell.entity_instance, storey_m: np.ndarray) -> None:
        """Two rectangular columns against the long outer walls, two round ones on the short sides."""
        specs = [
            ("Column R1", (15.0, 0.5), ("rect", 0.4, 0.4)),
            ("Column R2", (15.0, 19.5), ("rect", 0.4, 0.4)),
            ("Column C1", (0.6, 10.0), ("circle", 0.2)),
            ("Column C2", (29.4, 10.0), ("circle", 0.2)),
        ]
        place2d = self.f.createIfcAxis2Placement2D(self.f.createIfcCartesianPoint((0.0, 0.0)))
        for name, (x, y), shape in specs:
            col = self.create("IfcColumn", name, "COLUMN")
            ifcopenshell.api.spatial.assign_container(self.f, products=[col], relating_structure=storey)
            self.place(col, storey_m @ frame(x, y, 0.0, 0.0))
            if shape[0] == "rect":
                profile = self.f.createIfcRectangleProfileDef(
                    "AREA", name, place2d, self.mm(shape[1]), self.mm(shape[2])
                )
            else:
                profile = self.f.createIfcCircleProfileDef("AREA", name, place2d, self.mm(shape[1]))
            ifcopenshell.api.geometry.assign_representation(
                self.f, product=col, representation=self.extrude(profile, WALL_HEIGHT)
            )

    def spaces(
        self,
        storey: ifcopenshell.entity_instance,
        storey_m: np.ndarray,
        level: str,
        walls: dict[str, ifcopenshell.entity_instance],
    ) -> None:
        """The ring corridor (a profile with a void) and the rooms, with physical space boundaries
        to the walls that enclose the corridor."""
        outer = [(X0, Y0), (X1, Y0), (X1, Y1), (X0, Y1)]
        inner = [(IX0, IY0), (IX1, IY0), (IX1, IY1), (IX0, IY1)]
        corridor_profile = self.f.createIfcArbitraryProfileDefWithVoids(
            "AREA", "Corridor", self.polyline(outer), [self.polyline(inner)]
        )
        outlines = [("Corridor", corridor_profile)] + [
            (n, self.f.createIfcArbitraryClosedProfileDef("AREA", n, self.polyline(pts)))
            for n, pts in rooms()
        ]
        for name, profile in outlines:
            space = self.create("IfcSpace", f"{level} {name}", "INTERNAL")
            space.LongName = name
            ifcopenshell.api.aggregate.assign_object(self.f, products=[space], relating_object=storey)
            self.place(space, storey_m)
            ifcopenshell.api.geometry.assign_representation(
                self.f, product=space, representation=self.extrude(profile, WALL_HEIGHT)
            )
            if name != "Corridor":
                continue
            for wall in walls.values():
                if wall.Name.startswith(("Outer", "Curtain", "Inner")):
                    self.f.createIfcRelSpaceBoundary(
                        ifcopenshell.guid.new(),
                        None,
                        None,
                        None,
                        space,
                        wall,
                        None,
                        "PHYSICAL",
                        "EXTERNAL" if wall.Name.startswith(("Outer", "Curtain")) else "INTERNAL",
                    )


def deterministic_ids(f: ifcopenshell.file, seed: int = SEED) -> None:
    """Replace every GlobalId with one from a seeded generator, in STEP id order."""
    rng = random.Random(seed)
    for entity in sorted(f.by_type("IfcRoot"), key=lambda e: e.id()):
        entity.GlobalId = ifcopenshell.guid.compress(uuid.UUID(int=rng.getrandbits(128), version=4).hex)


def georeference(b: Builder) -> None:
    """An IfcMapConversion from the model context to WGS 84 / UTM zone 31N (added last, so the
    STEP ids of everything else stay as they were)."""
    metre = b.f.create_entity("IfcSIUnit", UnitType="LENGTHUNIT", Name="METRE")
    crs = b.f.create_entity(
        "IfcProjectedCRS",
        Name=MAP_CRS,
        Description="WGS 84 / UTM zone 31N",
        GeodeticDatum="WGS84",
        MapUnit=metre,
    )
    a = math.radians(MAP_X_AXIS_DEG)
    b.f.create_entity(
        "IfcMapConversion",
        SourceCRS=b.model,
        TargetCRS=crs,
        Eastings=MAP_ORIGIN[0],
        Northings=MAP_ORIGIN[1],
        OrthogonalHeight=MAP_ORIGIN[2],
        XAxisAbscissa=math.cos(a),
        XAxisOrdinate=math.sin(a),
        Scale=UNIT,  # model millimetres -> map metres
    )


def build() -> ifcopenshell.file:
    b = Builder()
    for name, elevation in STOREYS:
        b.storey(name, elevation)
    georeference(b)
    deterministic_ids(b.f)
    b.f.header.file_name.time_stamp = "2026-01-01T00:00:00"
    b.f.header.file_name.name = "building.ifc"
    return b.f


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=Path(__file__).with_name("building.ifc"))
    args = parser.parse_args(argv)
    f = build()
    f.write(str(args.output))
    print(
        f"{args.output}: {len(f.by_type('IfcWall')) + len(f.by_type('IfcCurtainWall'))} walls, "
        f"{len(f.by_type('IfcDoor'))} doors, {len(f.by_type('IfcColumn'))} columns, "
        f"{len(f.by_type('IfcBuildingStorey'))} storeys"
    )


if __name__ == "__main__":
    main()
