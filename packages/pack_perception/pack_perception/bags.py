"""Reading and writing ROS 2 bags of PointCloud2 (sqlite3 or MCAP) with the pure-Python rosbags.

Recordings of a realsense2_camera driver replay without ROS installed, and tests (or a user with
the simulator) can write bags in the driver's exact layout: x, y, z FLOAT32 at 0, 4, 8 and the
packed rgb at 16, point_step 20, in the camera's optical frame.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pack_msgs_py.pointcloud2 import FLOAT32, Cloud, CloudFormatError, FieldSpec, msg_to_cloud, pack_rgb

REALSENSE_FRAME = "camera_depth_optical_frame"
"""realsense2_camera's cloud frame (x right, y down, z forward)."""

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"


class BagError(ValueError):
    """A bag cannot be read as asked (missing, corrupt, no such topic); the message says why."""


@dataclass(frozen=True)
class BagCloud:
    """One cloud from a bag: the decoded points and when it was recorded."""

    cloud: Cloud
    received_points: int
    timestamp_ns: int
    topic: str


def _typestore():  # noqa: ANN202 - rosbags' Typestore
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def realsense_layout(xyz: np.ndarray, rgb: np.ndarray | None) -> tuple[list[FieldSpec], int, bytes]:
    """Points in realsense2_camera's PointCloud2 layout: x y z at 0 4 8, (pad), rgb at 16, step 20."""
    n = len(xyz)
    buf = np.zeros(n, dtype=np.dtype({"names": ["x", "y", "z", "rgb"], "formats": ["<f4"] * 4,
                                      "offsets": [0, 4, 8, 16], "itemsize": 20}))  # fmt: skip
    buf["x"], buf["y"], buf["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    fields = [FieldSpec("x", 0, FLOAT32), FieldSpec("y", 4, FLOAT32), FieldSpec("z", 8, FLOAT32)]
    if rgb is not None:
        buf["rgb"] = pack_rgb(rgb)
        fields.append(FieldSpec("rgb", 16, FLOAT32))
    return fields, 20, buf.tobytes()


def write_cloud_bag(
    path: str | Path,
    topic: str,
    clouds: Iterable[tuple[int, np.ndarray, np.ndarray | None]],
    frame_id: str = REALSENSE_FRAME,
    storage: str = "sqlite3",
) -> Path:
    """Write (timestamp_ns, xyz, rgb) clouds in the realsense layout as a ROS 2 bag folder.

    ``storage``: sqlite3 or mcap. rosbags refuses an existing path, so this never overwrites.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _typestore()
    PointCloud2, PointField = ts.types[POINTCLOUD2], ts.types["sensor_msgs/msg/PointField"]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
    if storage not in plugins:
        raise BagError(f"storage must be sqlite3 or mcap, got {storage!r}")
    path = Path(path)
    with Writer(path, version=9, storage_plugin=plugins[storage]) as writer:
        conn = writer.add_connection(topic, POINTCLOUD2, typestore=ts)
        for stamp_ns, xyz, rgb in clouds:
            fields, step, data = realsense_layout(np.asarray(xyz, np.float32), rgb)
            msg = PointCloud2(
                header=Header(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=frame_id),
                height=1,
                width=len(xyz),
                fields=[
                    PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=1) for f in fields
                ],
                is_bigendian=False,
                point_step=step,
                row_step=step * len(xyz),
                data=np.frombuffer(data, np.uint8),
                is_dense=bool(np.isfinite(xyz).all()),
            )
            writer.write(conn, stamp_ns, ts.serialize_cdr(msg, POINTCLOUD2))
    return path


def bag_topics(path: str | Path) -> dict[str, str]:
    """Topic -> message type of every connection in a bag."""
    from rosbags.highlevel import AnyReader

    try:
        with AnyReader([Path(path)], default_typestore=_typestore()) as reader:
            return {c.topic: c.msgtype for c in reader.connections}
    except Exception as exc:  # rosbags raises its own error types for missing or corrupt bags
        raise BagError(f"cannot read bag {path}: {exc}") from None


def read_cloud_bag(path: str | Path, topic: str) -> Iterator[BagCloud]:
    """The PointCloud2 messages of ``topic`` in recording order, decoded (any field layout)."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {path} does not exist")
    try:
        reader = AnyReader([path], default_typestore=_typestore())
        reader.open()
    except Exception as exc:
        raise BagError(f"cannot read bag {path}: {exc}") from None
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            known = {c.topic: c.msgtype for c in reader.connections}
            raise BagError(f"bag {path} has no topic {topic!r} (topics: {known})")
        if conns[0].msgtype != POINTCLOUD2:
            raise BagError(f"topic {topic!r} in {path} holds {conns[0].msgtype}, not {POINTCLOUD2}")
        for conn, timestamp, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            try:
                cloud = msg_to_cloud(msg)  # a rosbags message has the PointCloud2 attributes
            except CloudFormatError as exc:
                raise BagError(f"{path} {topic} at {timestamp} ns: {exc}") from None
            yield BagCloud(cloud, int(msg.width) * int(msg.height), int(timestamp), topic)
    finally:
        reader.close()
