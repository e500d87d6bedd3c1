"""``bimloc compare --bcf OUT.bcf``: the comparison's findings as BCF 3.0 or 2.1 topics.

Written with bcf-client (IfcOpenShell's BCF library). An existing file is read and updated in
place: a topic bimloc wrote before (same GUID, see :mod:`bimloc.mapping.bcf_topics`) gets the
new title, description, viewpoint and snapshot and one comment per comparison; a topic whose
element a later comparison confirms is marked Resolved; topics and comments anyone else wrote
are kept as they are. The file is replaced atomically (written beside, then renamed).
"""

from __future__ import annotations

import datetime as dt
import os
import re
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from bimloc.core.errors import BimlocError
from bimloc.core.files import check_writable
from bimloc.mapping.bcf_topics import TOPIC_TYPES, Finding, Judged, derived_guid

VERSIONS = ("3.0", "2.1")
STATUSES = ("Open", "Resolved")
LABEL = "bimloc"


@dataclass(frozen=True)
class BcfSummary:
    """What writing a BCF file did (counts of topics), so a re-run shows it updated, not added."""

    path: Path
    version: str
    created: int
    updated: int
    resolved: int
    topics: int  # in the file after writing, bimloc's and others'

    def line(self) -> str:
        return (
            f"BCF {self.version} {self.path}: {self.created} topics new, {self.updated} updated, "
            f"{self.resolved} resolved ({self.topics} in the file)"
        )


def _model(version: str) -> ModuleType:
    if version == "3.0":
        import bcf.v3.model as mdl
    else:
        import bcf.v2.model as mdl
    return mdl


def _now():
    from xsdata.models.datatype import XmlDateTime

    return XmlDateTime.from_datetime(dt.datetime.now(dt.timezone.utc).replace(microsecond=0))


def check_file(path: Path, version: str) -> None:
    """Refuse, before any work, a ``--bcf`` file that exists and is not BCF ``version``."""
    if version not in VERSIONS:
        raise BimlocError(f"--bcf-version {version}: choose 3.0 or 2.1")
    if path.exists():
        _open(path, version, "").close()
    else:
        check_writable(path)


def _open(path: Path, version: str, project: str):
    """The BCF file at ``path`` (or a new one), checked to be of ``version``."""
    if not path.exists():
        if version == "3.0":
            from bcf.v3.bcfxml import BcfXml
        else:
            from bcf.v2.bcfxml import BcfXml
        return BcfXml.create_new(project)
    if path.is_dir():
        raise BimlocError("is a directory, not a BCF file", path)
    import zipfile

    import bcf.bcfxml

    try:
        found = bcf.bcfxml.load(path)  # the reader for the version its bcf.version names
        found_version = found.version.version_id
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise BimlocError(f"not a BCF file ({exc})", path) from None
    except Exception as exc:  # xsdata's parser errors have no common public base
        raise BimlocError(f"not a readable BCF file ({type(exc).__name__}: {exc})", path) from None
    if found_version != version:
        found.close()
        raise BimlocError(
            f"the file is BCF {found_version}, not {version} (pass --bcf-version {found_version})", path
        )
    return found


_IFC_GUID = re.compile(r"^[0-9A-Za-z_$]{22}$")


def _component(mdl: ModuleType, global_id: str):
    """An element as a BCF component: its IfcGuid, or (for an id that is not an IFC GlobalId,
    such as a synthetic map's) the schema's tool-specific AuthoringToolId."""
    if _IFC_GUID.match(global_id):
        return mdl.Component(ifc_guid=global_id)
    return mdl.Component(authoring_tool_id=global_id, originating_system="bimloc")


def _visinfo(mdl: ModuleType, version: str, f: Finding, guid: str):
    cam = f.camera
    kw = {"aspect_ratio": 1.0} if version == "3.0" else {}
    camera = mdl.OrthogonalCamera(
        camera_view_point=mdl.Point(x=cam.position[0], y=cam.position[1], z=cam.position[2]),
        camera_direction=mdl.Direction(x=0.0, y=0.0, z=-1.0),
        camera_up_vector=mdl.Direction(x=cam.up[0], y=cam.up[1], z=cam.up[2]),
        view_to_world_scale=cam.view_height,
        **kw,
    )
    # a BCF clipping plane hides the side its direction points to: everything above the plan cut
    plane = mdl.ClippingPlane(
        location=mdl.Point(x=cam.position[0], y=cam.position[1], z=cam.clip_z),
        direction=mdl.Direction(x=0.0, y=0.0, z=1.0),
    )
    components = mdl.Components(
        selection=mdl.ComponentSelection(component=[_component(mdl, g) for g in f.global_ids])
        if f.global_ids
        else None,
        visibility=mdl.ComponentVisibility(default_visibility=True),
    )
    return mdl.VisualizationInfo(
        guid=guid,
        components=components,
        orthogonal_camera=camera,
        clipping_planes=mdl.VisualizationInfoClippingPlanes(clipping_plane=[plane]),
    )


class _Topics:
    """The version-specific parts of editing a topic (BCF 2.1 keeps comments and viewpoints on
    the markup, 3.0 on the topic, with wrapper elements)."""

    def __init__(self, version: str) -> None:
        self.version = version
        self.mdl = _model(version)

    def new(self, guid: str, author: str, now):
        if self.version == "3.0":
            from bcf.v3.topic import TopicHandler
        else:
            from bcf.v2.topic import TopicHandler
        topic = self.mdl.Topic(
            guid=guid, title="", creation_date=now, creation_author=author, topic_type="", topic_status=""
        )
        th = TopicHandler(topic_dir=Path(guid))
        th.markup = self.mdl.Markup(topic=topic)
        return th

    def comments(self, th) -> list:
        if self.version == "3.0":
            if th.topic.comments is None:
                th.topic.comments = self.mdl.TopicComments()
            return th.topic.comments.comment
        return th.markup.comment

    def viewpoints(self, th) -> list:
        if self.version == "3.0":
            if th.topic.viewpoints is None:
                th.topic.viewpoints = self.mdl.TopicViewpoints()
            return th.topic.viewpoints.view_point
        return th.markup.viewpoints

    def set_lists(self, th, labels: list[str], links: list[str]) -> None:
        t = th.topic
        if self.version == "3.0":
            t.labels = self.mdl.TopicLabels(label=labels)
            t.reference_links = self.mdl.TopicReferenceLinks(reference_link=links)
        else:
            t.labels = labels
            t.reference_link = links

    def comment(self, th, guid: str, text: str, author: str, now, viewpoint: str | None) -> None:
        existing = self.comments(th)
        if any(c.guid == guid for c in existing):
            return
        vp = self.mdl.CommentViewpoint(guid=viewpoint) if viewpoint else None
        existing.append(self.mdl.Comment(guid=guid, date=now, author=author, comment=text, viewpoint=vp))

    def set_viewpoint(self, th, f: Finding, guid: str) -> None:
        """Replace the topic's bimloc viewpoint (same GUID) with ``f``'s, snapshot included."""
        if self.version == "3.0":
            from bcf.v3.visinfo import VisualizationInfoHandler
        else:
            from bcf.v2.visinfo import VisualizationInfoHandler
        name = f"{guid}.bcfv"
        vps = self.viewpoints(th)
        vps[:] = [v for v in vps if v.guid != guid]
        th.viewpoints.pop(name, None)
        handler = VisualizationInfoHandler(_visinfo(self.mdl, self.version, f, guid), snapshot=f.snapshot)
        th.add_visinfo_handler(handler, snapshot_filename=f"{guid}.png" if f.snapshot else None)


def _extensions(bcf, mdl: ModuleType) -> None:
    """Declare bimloc's topic types, statuses and label in a 3.0 file's extensions.xml (kept
    beside whatever the file already declares)."""
    ext = bcf.extensions or mdl.Extensions()

    def merged(current, wrapper, field: str, values) -> object:
        have = list(getattr(current, field)) if current is not None else []
        return wrapper(**{field: have + [v for v in values if v not in have]})

    ext.topic_types = merged(ext.topic_types, mdl.ExtensionsTopicTypes, "topic_type", TOPIC_TYPES.values())
    ext.topic_statuses = merged(ext.topic_statuses, mdl.ExtensionsTopicStatuses, "topic_status", STATUSES)
    ext.topic_labels = merged(
        ext.topic_labels, mdl.ExtensionsTopicLabels, "topic_label", [LABEL, *TOPIC_TYPES]
    )
    bcf.extensions = ext


def write_bcf(
    path: Path,
    found: list[Finding],
    judged: list[Judged],
    comparison: str,
    version: str = "3.0",
    author: str = "bimloc",
    project: str = "bimloc comparisons",
) -> BcfSummary:
    """Create or update the BCF file ``path`` with ``found`` (one topic each) and close the
    topics of ``judged`` elements that are now confirmed."""
    if version not in VERSIONS:
        raise BimlocError(f"--bcf-version {version}: choose 3.0 or 2.1")
    bcf = _open(path, version, project)
    ed = _Topics(version)
    now = _now()
    created = updated = resolved = 0
    try:
        topics = bcf.topics
        for f in found:
            th = topics.get(f.guid)
            if th is None:
                th = topics[f.guid] = ed.new(f.guid, author, now)
                created += 1
            else:
                updated += 1
                th.topic.modified_date, th.topic.modified_author = now, author
            t = th.topic
            t.title, t.description = f.title, f.description
            t.topic_type, t.topic_status = TOPIC_TYPES[f.kind], "Open"
            ed.set_lists(th, [LABEL, f.kind], list(f.links))
            vp = derived_guid(f.guid, "plan")
            ed.set_viewpoint(th, f, vp)
            ed.comment(th, derived_guid(f.guid, comparison), f"{comparison}: {f.title}.", author, now, vp)
        for j in judged:
            th = topics.get(j.guid)
            if th is None:
                continue
            if j.status == "confirmed" and th.topic.topic_status != "Resolved":
                th.topic.topic_status, th.topic.modified_date, th.topic.modified_author = (
                    "Resolved",
                    now,
                    author,
                )
                resolved += 1
            ed.comment(th, derived_guid(j.guid, comparison), f"{comparison}: {j.text}", author, now, None)
        if version == "3.0":
            _extensions(bcf, ed.mdl)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        bcf.save(tmp)
        count = len(topics)
    finally:
        bcf.close()
    os.replace(tmp, path)
    return BcfSummary(path, version, created, updated, resolved, count)


def export_bcf(run, store: str, path: Path, version: str = "3.0", author: str | None = None) -> BcfSummary:
    """The BCF file of a finished comparison ``run`` (:class:`bimloc.mapping.run.CompareRun`):
    reads the storey's features and its place in the IFC world from ``store``, draws the
    snapshots, writes or updates ``path``."""
    from bimloc.mapping.bcf_topics import findings, with_snapshots
    from bimloc.query.georef import storey_world
    from bimloc.query.map import storey_features
    from bimloc.query.open import opened

    check_file(path, version)
    rep = run.report
    with opened(store, read_only=True) as gs:
        feats = storey_features(gs, rep["storey"])
        world, placed = storey_world(gs, rep["storey"])
    found, judged = findings(rep, run.result, feats, world, placed)
    found = with_snapshots(found, run.result, feats)
    return write_bcf(path, found, judged, rep["comparison"], version, author or "bimloc")
