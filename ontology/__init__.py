"""The shared vocabulary: namespaces, the robot ontology's terms and the IRI scheme for models,
graphs, storeys and features. Every layer names things through this module, so the graph has one
spelling for each idea.

The robot ontology itself (OWL + SHACL + perception rules) is data: ``bimloc.ttl``,
``shapes.ttl`` and ``rules.ttl`` beside this file.
"""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

BLC = "https://w3id.org/bimloc#"  # the robot ontology
GEO = "http://www.opengis.net/ont/geosparql#"
GEOF = "http://www.opengis.net/def/function/geosparql/"
UOM = "http://www.opengis.net/def/uom/OGC/1.0/"
SF = "http://www.opengis.net/ont/sf#"
SOSA = "http://www.w3.org/ns/sosa/"
SSN = "http://www.w3.org/ns/ssn/"
PROV = "http://www.w3.org/ns/prov#"
BOT = "https://w3id.org/bot#"
RDF = "http://www.w3.org/1999/02/22-rdf-syntax-ns#"
RDFS = "http://www.w3.org/2000/01/rdf-schema#"
OWL = "http://www.w3.org/2002/07/owl#"
XSD = "http://www.w3.org/2001/XMLSchema#"
SH = "http://www.w3.org/ns/shacl#"
EXPRESS = "https://w3id.org/express#"
LIST = "https://w3id.org/list#"
IFC2X3 = "http://standards.buildingsmart.org/IFC/DEV/IFC2x3/TC1/OWL#"
IFC4 = "http://standards.buildingsmart.org/IFC/DEV/IFC4/ADD2_TC1/OWL#"
IFC4X3 = "http://standards.buildingsmart.org/IFC/DEV/IFC4_3/ADD2/OWL#"

IFCOWL_NS = {"IFC2X3": IFC2X3, "IFC4": IFC4, "IFC4X3_ADD2": IFC4X3}

PREFIXES = {
    "blc": BLC,
    "geo": GEO,
    "geof": GEOF,
    "uom": UOM,
    "sf": SF,
    "sosa": SOSA,
    "ssn": SSN,
    "prov": PROV,
    "bot": BOT,
    "rdf": RDF,
    "rdfs": RDFS,
    "owl": OWL,
    "xsd": XSD,
    "sh": SH,
    "express": EXPRESS,
    "list": LIST,
}


def sparql_prefixes() -> str:
    """PREFIX lines for every namespace above, for queries written by hand."""
    return "".join(f"PREFIX {p}: <{ns}>\n" for p, ns in PREFIXES.items())


# --- Robot ontology terms (names from the paper where it has them) ---------------------------
OBJECT_FEATURE_REPRESENTATION = BLC + "ObjectFeatureRepresentation"  # subclass of geo:Feature
WALL_FACE = BLC + "WallFaceFeature"  # a face polyline of a wall (LineString)
CORNER = BLC + "CornerFeature"  # a corner point shared by connected wall faces (Point)
COLUMN = BLC + "ColumnFeature"  # a column footprint (Polygon)
FEATURE_KINDS = {"wall_face": WALL_FACE, "corner": CORNER, "column": COLUMN}
KIND_OF = {iri: kind for kind, iri in FEATURE_KINDS.items()}

REPRESENTED_BY = BLC + "represented_by"  # element -> ObjectFeatureRepresentation
REPRESENTS = BLC + "represents"  # ObjectFeatureRepresentation -> element (inverse)
PERCEIVABLE_BY = BLC + "perceivable_by"  # ObjectFeatureRepresentation -> sensor type
DISABLED_FOR = BLC + "disabled_for"  # kept when perceivable_by is switched off, so it can be undone
GLOBAL_ID = BLC + "globalId"
IFC_CLASS = BLC + "ifcClass"
IS_GLASS = BLC + "isGlass"
IN_STOREY = BLC + "inStorey"  # feature -> storey (bot:Storey, the ifcOWL storey instance)
IN_SPACE = BLC + "inSpace"
STOREY_CRS = BLC + "crs"  # storey -> its local CRS IRI
# Georeferencing (from IfcMapConversion / IFC2X3 ePSet_MapConversion): on a storey's CRS IRI,
# E = easting + scale (a x - b y), N = northing + scale (b x + a y), H = height + scale z, for
# (x, y, z) in the storey frame (metres) and (a, b) = (xAxisAbscissa, xAxisOrdinate), a unit vector.
MAP_TRANSFORM = BLC + "mapTransform"  # storey CRS -> blc:MapTransform
MAP_TRANSFORM_CLASS = BLC + "MapTransform"  # prov:Entity, prov:wasDerivedFrom the IFC entity
TARGET_CRS = BLC + "targetCrs"  # MapTransform -> OGC CRS IRI (http://www.opengis.net/def/crs/EPSG/0/N)
TARGET_CRS_NAME = BLC + "targetCrsName"  # MapTransform -> the IFC's CRS name, e.g. "EPSG:32631"
MAP_EASTING = BLC + "originEasting"  # xsd:double, map units: the storey origin's easting
MAP_NORTHING = BLC + "originNorthing"  # xsd:double, map units
MAP_HEIGHT = BLC + "originHeight"  # xsd:double, map units: the storey origin's orthogonal height
MAP_X_ABSCISSA = BLC + "xAxisAbscissa"  # xsd:double: the storey x axis in the map (unit vector)
MAP_X_ORDINATE = BLC + "xAxisOrdinate"  # xsd:double
MAP_SCALE = BLC + "mapScale"  # xsd:double: map units per storey-frame metre
MAP_SOURCE = BLC + "mapConversionSource"  # "IfcMapConversion" | "ePSet_MapConversion"
MIN_FACE_LENGTH = BLC + "minFaceLength"  # storey/model -> xsd:double metres (from door widths)
SENSOR_TYPE = BLC + "SensorType"
LIDAR2D = BLC + "lidar2d"  # the 2D LiDAR sensor type (individual of blc:Lidar2D)
SENSORS = {"lidar2d": LIDAR2D}
LIDAR2D_CLASS = BLC + "Lidar2D"  # rdfs:subClassOf sosa:Sensor
MOUNTING_HEIGHT = BLC + "mountingHeight"  # sensor type -> xsd:double metres above the storey
START_CORNER = BLC + "startCorner"  # wall face -> the CornerFeature at its first vertex
END_CORNER = BLC + "endCorner"  # wall face -> the CornerFeature at its last vertex
ELEVATION = BLC + "elevation"  # storey -> xsd:double metres (z of its frame in the world)
WORLD_X = BLC + "worldX"  # storey -> xsd:double metres: x of its frame's origin in the model's world
WORLD_Y = BLC + "worldY"  # storey -> xsd:double metres (z is blc:elevation)
WORLD_YAW = BLC + "worldYaw"  # storey -> xsd:double radians: its x axis from the world x axis, about z
CONNECTED_BY = BLC + "connectedBy"  # corner -> the IfcRelConnectsPathElements it realises
COLLINEAR = BLC + "collinear"  # corner -> xsd:boolean: a straight joint, not a visible corner
FOOTPRINT_SOURCE = BLC + "footprintSource"  # column feature -> "profile" | "section"
SYNTHETIC_FOR = BLC + "syntheticStoreyFor"  # storey made for a container that is not a storey
CUT_HEIGHT = BLC + "cutHeight"  # storey -> xsd:double metres: the section height of its map
# Perception rules (rules.ttl): data, so a user can change what each sensor perceives.
PERCEPTION_RULE = BLC + "PerceptionRule"
APPLIES_TO_CLASS = BLC + "appliesToClass"  # rule -> IFC class name (subtypes included)
FEATURE_KIND = BLC + "featureKind"  # rule -> feature class the element yields
PERCEIVED_BY = BLC + "perceivedBy"  # rule -> sensor type whose perceivable_by the features get
GLASS_RULE = BLC + "glass"  # rule -> xsd:boolean: elements of the class are glass
DOOR_MARGIN = BLC + "doorMargin"  # map settings -> metres added to the widest door
DEFAULT_MIN_FACE_LENGTH = BLC + "defaultMinFaceLength"  # when a model has no doors (paper: 1.2)
MAP_SETTINGS = BLC + "mapSettings"  # the individual holding the map settings in rules.ttl
# Provenance of localization and comparison (PROV-O aligned; written by localizer/mapping).
ASSOCIATION = BLC + "Association"  # a measurement associated with a map feature (prov:Entity)
LOCALIZATION_RUN = BLC + "LocalizationRun"  # prov:Activity
# Association properties (written by the localizer; read by `bimloc explain`).
OF_FEATURE = BLC + "ofFeature"  # Association -> the ObjectFeatureRepresentation (also prov:used)
OF_ELEMENT = BLC + "ofElement"  # Association -> the IFC element (ifcOWL instance)
SCAN_INDEX = BLC + "scanIndex"  # xsd:integer
POSE_X, POSE_Y, POSE_YAW = BLC + "poseX", BLC + "poseY", BLC + "poseYaw"  # estimate, storey frame
MEASUREMENT_KIND = BLC + "measurementKind"  # "wall" (distance/angle) | "corner" | "column" (range/bearing)
MEASURED_DISTANCE = BLC + "measuredDistance"  # wall: metres
MEASURED_ANGLE = BLC + "measuredAngle"  # wall: normal direction in the robot frame, rad
MEASURED_RANGE = BLC + "measuredRange"  # corner/column: metres
MEASURED_BEARING = BLC + "measuredBearing"  # corner/column: rad
WALL_OFFSET = BLC + "wallOffset"  # xsd:double metres: the face's estimated offset from the model
RESIDUAL = BLC + "residual"  # xsd:double, whitened (sigma units) at the final estimate
INLIER = BLC + "inlier"  # xsd:boolean: the robust optimiser kept it
# Pose uncertainty (written by the localizer per keyframe; read by `bimloc explain`).
POSE_ESTIMATE = BLC + "PoseEstimate"  # a pose of the run with its marginal covariance (prov:Entity)
COV_XX, COV_XY, COV_XYAW = BLC + "covXX", BLC + "covXY", BLC + "covXYaw"  # m^2, m^2, m rad
COV_YY, COV_YYAW, COV_YAWYAW = BLC + "covYY", BLC + "covYYaw", BLC + "covYawYaw"  # m^2, m rad, rad^2
SIGMA_MAJOR = BLC + "sigmaMajor"  # xsd:double m: largest position standard deviation
WEAK_DIRECTION = BLC + "weakDirection"  # xsd:double rad, storey frame: the direction of sigmaMajor
DEGENERATE = BLC + "degenerate"  # xsd:boolean: sigmaMajor beyond the run's degenerate_sigma
COMPARISON = BLC + "Comparison"  # as-built vs BIM comparison (prov:Activity)
ELEMENT_DEVIATION = BLC + "ElementDeviation"  # one element's comparison result (prov:Entity)
DEVIATION_STATUS = BLC + "DeviationStatus"  # class of the status individuals below
STATUS = BLC + "status"  # ElementDeviation -> DeviationStatus
CONFIRMED = BLC + "confirmed"
DISPLACED = BLC + "displaced"
ABSENT = BLC + "absent"
UNOBSERVED = BLC + "unobserved"
UNMODELLED = BLC + "unmodelled"
STATUSES = {s: BLC + s for s in ("confirmed", "displaced", "absent", "unobserved", "unmodelled")}
# ElementDeviation details (written by mapping/writeback.py) and catalog commit markers.
DEVIATION_OF = BLC + "deviationOf"  # ElementDeviation -> element (ifcOWL instance)
ABOUT_FEATURE = BLC + "aboutFeature"  # ElementDeviation -> the feature(s) judged
OFFSET = BLC + "offset"  # xsd:double metres (length of the offset vector)
OFFSET_X = BLC + "offsetX"  # xsd:double metres, storey frame
OFFSET_Y = BLC + "offsetY"
ANGLE = BLC + "angle"  # xsd:double radians, observed minus modelled direction
COVERAGE = BLC + "coverage"  # xsd:double 0..1, share of the element's surface with evidence
PROPOSED_DISABLE = BLC + "proposesDisabling"  # Comparison -> feature it proposes to switch off
COMPLETE = BLC + "complete"  # catalog marker: xsd:boolean, written last
PENDING_GRAPH = BLC + "pendingGraph"  # model -> graph being loaded (crash recovery drops it)
GRAPH = BLC + "graph"  # catalog entry -> its named graph
WRITE_BATCH = BLC + "WriteBatch"  # one idempotent write (its id names it), in BATCH_GRAPH
QUAD_COUNT = BLC + "quadCount"  # xsd:integer, quads a write batch added
WRITTEN_BY_CALL = BLC + "writtenByCall"  # a write batch -> the random token of the request that applied it
LAST_CHANGE = BLC + "lastChange"  # xsd:integer, the change log's counter (CHANGE_GRAPH)
CHANGE_NUMBER = BLC + "changeNumber"  # xsd:integer, a switch's number in the change log

AS_WKT = GEO + "asWKT"
HAS_GEOMETRY = GEO + "hasGeometry"
WKT_LITERAL = GEO + "wktLiteral"

# --- IRI scheme -------------------------------------------------------------------------------
BASE = "https://w3id.org/bimloc/"


def slug(text: str) -> str:
    """A stable IRI-safe token for a model name or run id."""
    out = re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-")
    return out or "model"


def model_base(model_id: str) -> str:
    """Base IRI of a model's ifcOWL instances, as IFCtoRDF's ``--baseURI``."""
    return f"{BASE}model/{slug(model_id)}/"


def ifcowl_graph(model_id: str) -> str:
    return f"{BASE}graph/{slug(model_id)}/ifcowl"


def map_graph(model_id: str) -> str:
    return f"{BASE}graph/{slug(model_id)}/map"


def run_graph(run_id: str) -> str:
    return f"{BASE}graph/run/{slug(run_id)}"


def comparison_graph(comparison_id: str) -> str:
    return f"{BASE}graph/compare/{slug(comparison_id)}"


TOGGLE_GRAPH = f"{BASE}graph/toggles"  # PROV record of perceivable_by switches
CATALOG_GRAPH = f"{BASE}graph/catalog"  # which models, runs, comparisons exist (commit markers)
BATCH_GRAPH = f"{BASE}graph/batches"  # the ids of write batches already applied (idempotent retries)
CHANGE_GRAPH = f"{BASE}graph/changes"  # the change log's counter, moved by every map change
CHANGE_LOG = f"{BASE}changes"  # the subject of the change log's counter


def batch_iri(batch_id: str) -> str:
    return f"{BASE}batch/{batch_id}"


def storey_crs(model_id: str, storey_step_id: int) -> str:
    """The local engineering CRS of a storey (its ObjectPlacement frame, metres)."""
    return f"{BASE}crs/{slug(model_id)}/storey/{storey_step_id}"


def epsg_crs(code: int) -> str:
    """The OGC IRI of an EPSG CRS, the form GeoSPARQL uses in ``wktLiteral`` prefixes."""
    return f"http://www.opengis.net/def/crs/EPSG/0/{int(code)}"


def map_transform_iri(crs: str) -> str:
    """The node holding a storey CRS's map transform."""
    return f"{crs}/map"


def wkt(crs: str, geometry_wkt: str) -> str:
    """A GeoSPARQL ``wktLiteral`` lexical form with the CRS IRI prefix."""
    return f"<{crs}> {geometry_wkt}"


def split_wkt(literal: str) -> tuple[str | None, str]:
    """(CRS IRI or None, bare WKT) from a ``wktLiteral`` lexical form."""
    s = literal.strip()
    if s.startswith("<"):
        end = s.index(">")
        return s[1:end], s[end + 1 :].strip()
    return None, s


def data_file(name: str) -> Path:
    """Path of an ontology data file shipped in the package (``bimloc.ttl``, ``shapes.ttl``...)."""
    return Path(str(resources.files(__name__).joinpath(name)))
