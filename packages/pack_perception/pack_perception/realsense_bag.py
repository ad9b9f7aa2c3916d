"""RealSense recordings (.bag from the RealSense Viewer or rs.recorder), read without librealsense.

A librealsense recording is a ROS 1 bag: per stream, images on
``/device_0/sensor_<i>/<Depth|Color>_<j>/image/data`` (Z16 depth as mono16/16UC1, colour as
rgb8/bgr8), intrinsics on ``.../info/camera_info``, the stream's pose relative to the device's
reference stream on ``.../tf/0``, and the depth scale on ``/device_0/sensor_<i>/option/Depth
Units/value``. Topics are found by pattern from the connection list, not assumed. Each depth frame
is deprojected with the depth intrinsics, moved into the colour camera with the extrinsics and
coloured from the colour frame nearest in time (lens distortion is ignored: D4xx streams are
rectified). ``write_realsense_bag`` writes the same layout, for tests and simulated recordings.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pack_perception.bags import BagError

DEPTH_IMAGE = re.compile(r"^/device_\d+/sensor_\d+/Depth_\d+/image/data$")
COLOR_IMAGE = re.compile(r"^/device_\d+/sensor_\d+/Color_\d+/image/data$")
DEPTH_UNITS = re.compile(r"^/device_\d+/sensor_\d+/option/Depth Units/value$")
DEFAULT_DEPTH_UNITS = 0.001


@dataclass(frozen=True)
class RealSenseFrame:
    """One depth frame as a cloud in the depth camera's optical frame, coloured where it can be."""

    xyz: np.ndarray  # (N, 3) float32, valid depth pixels only
    rgb: np.ndarray | None  # (N, 3) uint8
    timestamp_ns: int
    received_points: int  # depth pixels, valid or not


def _typestore():  # noqa: ANN202 - rosbags' Typestore
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC)


def _stream_prefix(image_topic: str) -> str:
    return image_topic.rsplit("/image/data", 1)[0]


def _transform_matrix(tf: object) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    t, q = tf.translation, tf.rotation  # type: ignore[attr-defined]
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    m[:3, 3] = (t.x, t.y, t.z)
    return m


def _image_array(msg: object) -> np.ndarray:
    h, w, enc = int(msg.height), int(msg.width), str(msg.encoding).lower()  # type: ignore[attr-defined]
    data = np.asarray(msg.data, np.uint8)  # type: ignore[attr-defined]
    step = int(msg.step)  # type: ignore[attr-defined]
    if enc in ("mono16", "16uc1", "z16"):
        dtype = ">u2" if msg.is_bigendian else "<u2"  # type: ignore[attr-defined]
        return np.ndarray((h, w), dtype, data, strides=(step, 2)).astype(np.uint16)
    if enc in ("rgb8", "bgr8"):
        img = np.ndarray((h, w, 3), np.uint8, data, strides=(step, 3, 1)).copy()
        return img[..., ::-1].copy() if enc == "bgr8" else img
    raise BagError(f"unsupported image encoding {msg.encoding!r}")  # type: ignore[attr-defined]


def deproject(depth: np.ndarray, k: np.ndarray, depth_units: float) -> tuple[np.ndarray, np.ndarray]:
    """Valid depth pixels -> (points (N, 3) in the optical frame, their pixel indices)."""
    v, u = np.nonzero(depth)
    z = depth[v, u].astype(np.float64) * depth_units
    x = (u - k[0, 2]) / k[0, 0] * z
    y = (v - k[1, 2]) / k[1, 1] * z
    return np.column_stack([x, y, z]), np.ravel_multi_index((v, u), depth.shape)


def colour_points(
    xyz_depth: np.ndarray, color: np.ndarray, k: np.ndarray, color_from_depth: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (N, 3), mask of points that project into the colour image)."""
    p = xyz_depth @ color_from_depth[:3, :3].T + color_from_depth[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(p[:, 0] / p[:, 2] * k[0, 0] + k[0, 2])
        v = np.rint(p[:, 1] / p[:, 2] * k[1, 1] + k[1, 2])
    h, w = color.shape[:2]
    ok = (p[:, 2] > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    rgb = np.zeros((len(p), 3), np.uint8)
    rgb[ok] = color[v[ok].astype(int), u[ok].astype(int)]
    return rgb, ok


def read_realsense_bag(path: str | Path) -> Iterator[RealSenseFrame]:
    """The recording's depth frames as coloured clouds, in recording order."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.is_file():
        raise BagError(f"RealSense recording {path} does not exist (a .bag file is expected)")
    try:
        reader = AnyReader([path], default_typestore=_typestore())
        reader.open()
    except Exception as exc:  # rosbags has its own error types for corrupt or foreign files
        raise BagError(f"cannot read RealSense recording {path}: {exc}") from None
    try:
        topics = {c.topic: c for c in reader.connections}

        def find(pattern: re.Pattern[str], what: str) -> str:
            hits = sorted(t for t in topics if pattern.match(t))
            if not hits:
                raise BagError(f"{path} has no {what} stream (topics: {sorted(topics)})")
            return hits[0]

        def first(topic: str) -> object | None:
            conn = topics.get(topic)
            if conn is None:
                return None
            for c, _t, raw in reader.messages(connections=[conn]):
                return reader.deserialize(raw, c.msgtype)
            return None

        depth_topic = find(DEPTH_IMAGE, "depth")
        color_topic = next((t for t in sorted(topics) if COLOR_IMAGE.match(t)), None)
        depth_info = first(_stream_prefix(depth_topic) + "/info/camera_info")
        if depth_info is None:
            raise BagError(f"{path} has no camera_info for {depth_topic}")
        k_depth = np.asarray(depth_info.K, np.float64).reshape(3, 3)  # type: ignore[attr-defined]
        units_topic = next((t for t in topics if DEPTH_UNITS.match(t)), None)
        units_msg = first(units_topic) if units_topic else None
        units = float(units_msg.data) if units_msg is not None else DEFAULT_DEPTH_UNITS  # type: ignore[attr-defined]

        colors: list[tuple[int, np.ndarray]] = []
        k_color = color_from_depth = None
        if color_topic is not None:
            color_info = first(_stream_prefix(color_topic) + "/info/camera_info")
            if color_info is None:
                raise BagError(f"{path} has no camera_info for {color_topic}")
            k_color = np.asarray(color_info.K, np.float64).reshape(3, 3)  # type: ignore[attr-defined]
            tf_depth, tf_color = (
                first(_stream_prefix(depth_topic) + "/tf/0"),
                first(_stream_prefix(color_topic) + "/tf/0"),
            )
            ref_from_depth = _transform_matrix(tf_depth) if tf_depth is not None else np.eye(4)
            ref_from_color = _transform_matrix(tf_color) if tf_color is not None else np.eye(4)
            color_from_depth = np.linalg.inv(ref_from_color) @ ref_from_depth
            for c, t, raw in reader.messages(connections=[topics[color_topic]]):
                colors.append((int(t), _image_array(reader.deserialize(raw, c.msgtype))))
        stamps = np.array([t for t, _ in colors], np.int64)

        for c, t, raw in reader.messages(connections=[topics[depth_topic]]):
            depth = _image_array(reader.deserialize(raw, c.msgtype))
            xyz, _ = deproject(depth, k_depth, units)
            rgb = None
            if colors:
                color = colors[int(np.argmin(np.abs(stamps - int(t))))][1]
                rgb, ok = colour_points(xyz, color, k_color, color_from_depth)  # type: ignore[arg-type]
                xyz, rgb = xyz[ok], rgb[ok]
            yield RealSenseFrame(xyz.astype(np.float32), rgb, int(t), int(depth.size))
    finally:
        reader.close()


def write_realsense_bag(
    path: str | Path,
    frames: Sequence[tuple[int, np.ndarray, np.ndarray]],
    k_depth: np.ndarray,
    k_color: np.ndarray,
    depth_units: float = DEFAULT_DEPTH_UNITS,
    color_in_depth: np.ndarray | None = None,
) -> Path:
    """Write (timestamp_ns, depth uint16 (H, W), colour uint8 (H, W, 3)) frames as a librealsense-
    layout ROS 1 bag; ``color_in_depth`` is the colour camera's pose in the depth camera (4x4)."""
    from rosbags.rosbag1 import Writer
    from scipy.spatial.transform import Rotation

    path = Path(path)
    if path.exists():
        raise BagError(f"{path} already exists; a recording is never overwritten")
    ts = _typestore()
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    pose = np.eye(4) if color_in_depth is None else np.asarray(color_in_depth, np.float64)

    def header(stamp_ns: int, frame: str) -> object:
        return Header(seq=0, stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=frame)

    def info(k: np.ndarray, h: int, w: int, stamp_ns: int) -> object:
        roi = T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        p = np.zeros((3, 4))
        p[:, :3] = k
        return T["sensor_msgs/msg/CameraInfo"](
            header=header(stamp_ns, ""), height=h, width=w, distortion_model="plumb_bob", D=np.zeros(5),
            K=np.asarray(k, np.float64).reshape(9), R=np.eye(3).reshape(9), P=p.reshape(12), binning_x=0,
            binning_y=0, roi=roi,
        )  # fmt: skip

    def transform(m: np.ndarray) -> object:
        x, y, z, w = Rotation.from_matrix(m[:3, :3]).as_quat()
        return T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=m[0, 3], y=m[1, 3], z=m[2, 3]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        )

    def image(stamp_ns: int, array: np.ndarray, encoding: str) -> object:
        data = np.ascontiguousarray(array)
        return T["sensor_msgs/msg/Image"](
            header=header(stamp_ns, ""), height=data.shape[0], width=data.shape[1], encoding=encoding,
            is_bigendian=0, step=data.strides[0], data=data.view(np.uint8).reshape(-1),
        )  # fmt: skip

    t0 = frames[0][0] if frames else 0
    h, w = frames[0][1].shape if frames else (0, 0)
    hc, wc = frames[0][2].shape[:2] if frames else (0, 0)
    depth_p, color_p = "/device_0/sensor_0/Depth_0", "/device_0/sensor_1/Color_0"
    with Writer(path) as writer:
        conns: dict[str, object] = {}

        def put(topic: str, msgtype: str, msg: object, stamp_ns: int) -> None:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], stamp_ns, ts.serialize_ros1(msg, msgtype))

        put("/file_version", "std_msgs/msg/UInt32", T["std_msgs/msg/UInt32"](data=3), t0)
        put(f"{depth_p}/info/camera_info", "sensor_msgs/msg/CameraInfo", info(k_depth, h, w, t0), t0)
        put(f"{color_p}/info/camera_info", "sensor_msgs/msg/CameraInfo", info(k_color, hc, wc, t0), t0)
        put(f"{depth_p}/tf/0", "geometry_msgs/msg/Transform", transform(np.eye(4)), t0)
        put(f"{color_p}/tf/0", "geometry_msgs/msg/Transform", transform(pose), t0)
        put("/device_0/sensor_0/option/Depth Units/value", "std_msgs/msg/Float32",
            T["std_msgs/msg/Float32"](data=depth_units), t0)  # fmt: skip
        for stamp_ns, depth, color in frames:
            put(
                f"{depth_p}/image/data",
                "sensor_msgs/msg/Image",
                image(stamp_ns, depth.astype("<u2"), "mono16"),
                stamp_ns,
            )
            put(f"{color_p}/image/data", "sensor_msgs/msg/Image", image(stamp_ns, color, "rgb8"), stamp_ns)
    return path
