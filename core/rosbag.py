"""ROS messages and bags through rosbags, for every layer that writes them (the simulator's
input bags, the localizer's output bags, the live node's messages).

One typestore per format: ROS 2 Jazzy (CDR; sqlite3 or mcap bags, and the wire format of
rmw_zenoh), ROS 1 Noetic (``.bag``; its store lacks ``tf2_msgs/TFMessage``, which is registered
here). :class:`Messages` builds messages that fit the store: ROS 1 headers carry ``seq``, ROS 2's
do not, and message types whose fields differ between the two (``visualization_msgs/Marker``)
are built by :meth:`Messages.make`, which gives every field not passed its zero value. A bag is
written into a hidden temporary path beside the target and renamed into place, so nothing
half-written remains.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import (
    Nodetype,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from bimloc.core.errors import BimlocError

FORMATS = ("ros1", "ros2-sqlite3", "mcap")
_ZERO = QosTime(0, 0)
LATCHED = Qos(
    QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, _ZERO, _ZERO,
    QosLiveliness.AUTOMATIC, _ZERO, False,
)  # fmt: skip
_NUMPY = {
    "bool": np.bool_, "int8": np.int8, "uint8": np.uint8, "byte": np.uint8, "char": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}  # fmt: skip


def typestore(fmt: str) -> Typestore:
    """The typestore for a bag format (``ros1``, ``ros2-sqlite3``, ``mcap``) or ``"ros2"``."""
    if fmt == "ros1":
        ts = get_typestore(Stores.ROS1_NOETIC)
        if "tf2_msgs/msg/TFMessage" not in ts.types:
            ts.register(
                get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
            )
        return ts
    return get_typestore(Stores.ROS2_JAZZY)


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` rad about z."""
    return (0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2)))


def ns(t: float) -> int:
    """Seconds -> integer nanoseconds (a bag's and a header's clock)."""
    return round(t * 1e9)


class Messages:
    """Builds messages for one typestore."""

    def __init__(self, ts: Typestore, ros1: bool) -> None:
        self.ts, self.ros1 = ts, ros1
        self.T = ts.types
        self.seq: dict[str, int] = {}

    def make(self, typename: str, **fields: Any) -> Any:
        """A ``typename`` message with ``fields``; every other field gets its zero value."""
        _consts, defs = self.ts.fielddefs[typename]
        values = {}
        for name, desc in defs:
            values[name] = fields[name] if name in fields else self._zero(desc)
        return self.T[typename](**values)

    def convert(self, msg: Any, typename: str) -> Any:
        """``msg`` (from any typestore, e.g. a ROS 1 bag's) as this store's ``typename``: fields
        the two share are copied, fields only this store has get their zero value (a ROS 1
        header's ``seq`` is dropped going to ROS 2, and zero coming back)."""
        _consts, defs = self.ts.fielddefs[typename]
        values = {}
        for name, (kind, detail) in defs:
            if not hasattr(msg, name):
                continue
            v = getattr(msg, name)
            if kind == Nodetype.NAME:
                v = self.convert(v, detail)
            elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) and detail[0][0] == Nodetype.NAME:
                v = [self.convert(x, detail[0][1]) for x in v]
            values[name] = v
        return self.make(typename, **values)

    def _zero(self, desc: tuple) -> Any:
        kind, detail = desc
        if kind == Nodetype.BASE:
            base = detail[0]
            return "" if base == "string" else (False if base == "bool" else 0)
        if kind == Nodetype.NAME:
            return self.make(detail)
        sub, length = (detail[0], detail[1]) if kind == Nodetype.ARRAY else (detail[0], 0)
        if sub[0] == Nodetype.BASE and sub[1][0] in _NUMPY:
            return np.zeros(length, _NUMPY[sub[1][0]])
        return [self._zero(sub) for _ in range(length)]

    def stamp(self, t_ns: int) -> Any:
        return self.T["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)

    def header(self, t_ns: int, frame: str, stream: str) -> Any:
        if self.ros1:
            n = self.seq[stream] = self.seq.get(stream, -1) + 1
            return self.T["std_msgs/msg/Header"](seq=n, stamp=self.stamp(t_ns), frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=self.stamp(t_ns), frame_id=frame)

    def point(self, x: float, y: float, z: float = 0.0) -> Any:
        return self.T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z))

    def pose(self, x: float, y: float, z: float, q: tuple[float, float, float, float]) -> Any:
        return self.T["geometry_msgs/msg/Pose"](
            position=self.point(x, y, z),
            orientation=self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def pose2d(self, pose: np.ndarray) -> Any:
        """A planar pose (x, y, yaw) as geometry_msgs/Pose at z = 0."""
        return self.pose(float(pose[0]), float(pose[1]), 0.0, yaw_quat(float(pose[2])))

    def transform(
        self, t_ns: int, parent: str, child: str, xyz: tuple[float, ...], q: tuple[float, ...]
    ) -> Any:
        tf = self.T["geometry_msgs/msg/Transform"](
            translation=self.T["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        return self.T["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_ns, parent, f"tf:{parent}"), child_frame_id=child, transform=tf
        )

    def tf(self, transforms: list[Any]) -> Any:
        return self.T["tf2_msgs/msg/TFMessage"](transforms=transforms)


def atomic(path: Path, overwrite: bool, write: Callable[[Path], None]) -> None:
    """Write to a hidden sibling, then rename over ``path`` (a file or a bag directory)."""
    if path.exists() and not overwrite:
        raise BimlocError("output exists (pass --force to replace it)", path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        write(tmp / path.name)
        old = tmp / ".old"
        if path.exists():
            path.rename(old)
        try:
            (tmp / path.name).rename(path)
        except OSError:
            if old.exists():
                old.rename(path)  # put the previous bag back
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_bag(
    path: str | Path,
    fmt: str,
    ts: Typestore,
    topics: dict[str, tuple[str, str]],
    items: Iterable[tuple[str, int, Any]],
    *,
    latched: tuple[str, ...] = (),
    callerid: str = "/bimloc",
    overwrite: bool = False,
) -> Path:
    """Write ``items`` (stream key, time ns, message) to a bag: ``ros1`` (a ``.bag`` file),
    ``ros2-sqlite3`` or ``mcap`` (a ROS 2 bag directory, rosbag2 metadata version 9).
    ``topics`` maps each stream key to (topic, type); ``latched`` streams are latched (ROS 1) or
    transient-local (ROS 2), as ``/tf_static`` must be. Messages go in sorted by time (stable)."""
    if fmt not in FORMATS:
        raise BimlocError(f"unknown bag format {fmt!r} (use one of {', '.join(FORMATS)})")
    path = Path(path)
    ros1 = fmt == "ros1"
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    ordered = sorted(items, key=lambda x: x[1])

    def _write(target: Path) -> None:
        if ros1:
            from rosbags.rosbag1 import Writer as Ros1Writer

            with Ros1Writer(target) as w:
                conns = {
                    k: w.add_connection(
                        topic, typ, typestore=ts, callerid=callerid, latching=1 if k in latched else None
                    )
                    for k, (topic, typ) in topics.items()
                }
                for k, t, msg in ordered:
                    w.write(conns[k], t, ser(msg, topics[k][1]))
            return
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Ros2Writer

        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        with Ros2Writer(target, version=9, storage_plugin=plugin) as w:
            conns = {
                k: w.add_connection(
                    topic, typ, typestore=ts, offered_qos_profiles=[LATCHED] if k in latched else ()
                )
                for k, (topic, typ) in topics.items()
            }
            for k, t, msg in ordered:
                w.write(conns[k], t, ser(msg, topics[k][1]))

    atomic(path, overwrite, _write)
    return path
