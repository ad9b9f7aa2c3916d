"""RealSense recordings (RealSense Viewer / rs.recorder): read without librealsense, and written.

Two layouts exist, both found by topic pattern, not assumed:

- ROS 1 .bag (librealsense up to 2.57, file version 4): per stream ``/device_0/sensor_<i>/<Depth|
  Color>_<j>/`` with ``info`` (realsense_msgs/StreamInfo), ``info/camera_info`` (CameraInfo, the
  distortion model by its SDK name), ``image/data`` (Image: Z16 depth as mono16, colour as rgb8 ...;
  the SDK appends bytes after the pixel data, so images are parsed by hand) and ``tf/<group>``
  (Transform); the depth units on ``/device_0/sensor_<i>/option/Depth_Units/value`` (Float32).
- ROS 2 .db3 (librealsense 2.58 and later; a bare sqlite3 file, no metadata.yaml): depth as
  sensor_msgs/CompressedImage on ``.../Depth_0/image/data/compressedDepth`` (12-byte header +
  16-bit PNG), colour on ``.../image/data/compressed`` (PNG), or raw Image on ``.../image/data``
  when recorded without compression; intrinsics as a string on ``.../camera_info``, extrinsics as
  strings on ``.../tf/ref_<group>``, the depth units as a string option, the frame number and
  timestamp in ``.../image/metadata``.

A stream's ``tf`` is the transform from its extrinsics group's reference to the stream (what
``get_extrinsics_to`` composes). Each depth frame becomes a cloud the way rs.pointcloud mapped to
the colour frame makes it (measured against pyrealsense2 2.59): deprojected in the depth optical
frame (``deproject_pixels``), moved into the colour camera with the extrinsics, projected with the
colour intrinsics and their distortion model (rs2_project_point_to_pixel), points hidden from the
colour camera removed (the SDK's occlusion heuristic), coloured from the colour frame nearest in
time; points that miss the colour image are dropped. So this reader and the SDK's
(``pack_perception.realsense_sdk``) give the same cloud for the same recording.

``realsense_reader.read_recording`` picks the SDK where pyrealsense2 is installed and this reader elsewhere.
``write_realsense_bag`` writes a ROS 1 .bag in the SDK's own layout (what the recorder writes up to
2.57), which pyrealsense2 2.59 plays back frame for frame; the current recorder writes .db3 only.
"""

from __future__ import annotations

import io
import re
import sqlite3
import struct
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np

from pack_perception.bags import BagError

DEFAULT_DEPTH_UNITS = 0.001
FILE_VERSION = 4  # librealsense's ROS 1 recording format, as 2.55-2.57 write it
DEVICE_NAME = "Simulated RealSense (pack_perception)"
DEVICE_SERIAL = "000000000000"  # a recording's device needs one for the SDK's pipeline to pick it

_STREAM = r"^/device_(?P<dev>\d+)/sensor_(?P<sensor>\d+)/(?P<kind>Depth|Color)_(?P<index>\d+)"
IMAGE_TOPIC = re.compile(_STREAM + r"/image/data(?P<compressed>/compressed|/compressedDepth)?$")
DEPTH_UNITS_TOPIC = re.compile(r"^/device_\d+/sensor_(?P<sensor>\d+)/option/Depth[ _]Units/value$")
TF_TOPIC = re.compile(_STREAM + r"/tf/(?:ref_)?(?P<group>\d+)$")

DISTORTION_MODELS = (
    "None",
    "Brown Conrady",
    "Inverse Brown Conrady",
    "Modified Brown Conrady",
    "Kannala Brandt4",
    "Ftheta",
)
"""librealsense's distortion models by the names its recordings use (rs2_distortion_to_string)."""

_MODEL_ALIASES = {"plumb_bob": "Brown Conrady", "equidistant": "Kannala Brandt4", "": "None"}
COLOR_ENCODINGS = {"rgb8": (0, 1, 2), "bgr8": (2, 1, 0), "rgba8": (0, 1, 2), "bgra8": (2, 1, 0)}
DEPTH_ENCODINGS = ("mono16", "16uc1", "z16")


def distortion_model(name: str) -> str:
    """A distortion model name as librealsense spells it (from its own, ROS's or pyrealsense2's names)."""
    key = str(name).strip()
    if key in DISTORTION_MODELS:
        return key
    if key.lower() in _MODEL_ALIASES:
        return _MODEL_ALIASES[key.lower()]
    spaced = key.replace("_", " ").lower()
    for model in DISTORTION_MODELS:
        if model.lower() == spaced:
            return model
    raise BagError(f"unknown distortion model {name!r} (known: {', '.join(DISTORTION_MODELS)})")


@dataclass(frozen=True)
class Intrinsics:
    """A stream's intrinsics in librealsense's convention: a pixel's integer index is its centre."""

    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float
    model: str = "Brown Conrady"  # what D4xx depth streams report, with zero coefficients
    coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "model", distortion_model(self.model))
        coeffs = tuple(float(c) for c in self.coeffs)
        if len(coeffs) != 5:
            raise BagError(f"intrinsics need 5 distortion coefficients, got {len(coeffs)}")
        object.__setattr__(self, "coeffs", coeffs)

    @classmethod
    def from_matrix(
        cls,
        k: np.ndarray,
        width: int,
        height: int,
        model: str = "Brown Conrady",
        coeffs: Sequence[float] = (),
    ) -> Intrinsics:
        k = np.asarray(k, np.float64)
        return cls(int(width), int(height), float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                   model, tuple(coeffs) or (0.0,) * 5)  # fmt: skip

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.ppx], [0.0, self.fy, self.ppy], [0.0, 0.0, 1.0]])


def _as_intrinsics(k: np.ndarray | Intrinsics, shape: tuple[int, ...]) -> Intrinsics:
    if isinstance(k, Intrinsics):
        return k
    return Intrinsics.from_matrix(k, shape[1], shape[0])


# --- projection as rs.pointcloud does it, vectorized -----------------------------------------------


def deproject_pixels(u: np.ndarray, v: np.ndarray, z: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Pixels at depths ``z`` (m) -> (N, 3) points, as rs.pointcloud deprojects them (measured against
    pyrealsense2 2.59 on x86-64): the pinhole for every model but Inverse Brown Conrady, which gets one
    forward step of its polynomial (the SDK's SSE path; rs2_deproject_pixel_to_point iterates instead).
    D4xx depth streams are rectified (zero coefficients), where every variant is the pinhole."""
    x = (np.asarray(u, np.float64) - intr.ppx) / intr.fx
    y = (np.asarray(v, np.float64) - intr.ppy) / intr.fy
    c = intr.coeffs
    if intr.model == "Inverse Brown Conrady" and any(c):
        r2 = x * x + y * y
        f = 1 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2
        x, y = (
            x * f + 2 * c[2] * x * y + c[3] * (r2 + 2 * x * x),
            y * f + 2 * c[3] * x * y + c[2] * (r2 + 2 * y * y),
        )
    z = np.asarray(z, np.float64)
    return np.column_stack([x * z, y * z, z])


def project_points(p: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """rs2_project_point_to_pixel for many points: (N, 2) pixel coordinates (u, v). rs.pointcloud
    projects into the colour image with it exactly for the Brown Conrady family and None (what
    D4xx colour streams use); for the fisheye models (Kannala Brandt4, Ftheta) it does not."""
    p = np.asarray(p, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    c = intr.coeffs
    if intr.model in ("Modified Brown Conrady", "Inverse Brown Conrady", "Brown Conrady") and any(c):
        r2 = x * x + y * y
        f = 1 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2
        xf, yf = x * f, y * f
        xt, yt = (xf, yf) if intr.model != "Brown Conrady" else (x, y)  # where the tangential terms act
        x, y = (
            xf + 2 * c[2] * xt * yt + c[3] * (r2 + 2 * xt * xt),
            yf + 2 * c[3] * xt * yt + c[2] * (r2 + 2 * yt * yt),
        )
    elif intr.model == "Ftheta":
        r = np.maximum(np.hypot(x, y), np.finfo(np.float32).eps)
        rd = 1.0 / c[0] * np.arctan(2 * r * np.tan(c[0] / 2.0))
        x, y = x * rd / r, y * rd / r
    elif intr.model == "Kannala Brandt4":
        r = np.maximum(np.hypot(x, y), np.finfo(np.float32).eps)
        theta = np.arctan(r)
        t2 = theta * theta
        rd = theta * (1 + t2 * (c[0] + t2 * (c[1] + t2 * (c[2] + t2 * c[3]))))
        x, y = x * rd / r, y * rd / r
    return np.column_stack([x * intr.fx + intr.ppx, y * intr.fy + intr.ppy])


def deproject(
    depth: np.ndarray, k: np.ndarray | Intrinsics, depth_units: float
) -> tuple[np.ndarray, np.ndarray]:
    """Valid depth pixels -> (points (N, 3) in the depth optical frame, their flat pixel indices)."""
    v, u = np.nonzero(depth)
    z = depth[v, u].astype(np.float64) * depth_units
    return deproject_pixels(u, v, z, _as_intrinsics(k, depth.shape)), np.ravel_multi_index(
        (v, u), depth.shape
    )


def pixel_lookup(uv: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous pixel coordinates -> (flat index of the nearest pixel, mask of those inside)."""
    with np.errstate(invalid="ignore"):
        col, row = np.floor(uv[:, 0] + 0.5), np.floor(uv[:, 1] + 0.5)
        ok = np.isfinite(col) & np.isfinite(row) & (col >= 0) & (col < width) & (row >= 0) & (row < height)
    index = np.zeros(len(uv), np.int64)
    index[ok] = row[ok].astype(np.int64) * width + col[ok].astype(np.int64)
    return index, ok


def colour_points(
    xyz_depth: np.ndarray, color: np.ndarray, k: np.ndarray | Intrinsics, color_from_depth: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (N, 3), mask of the points that project into the colour image)."""
    intr = _as_intrinsics(k, color.shape)
    p = xyz_depth @ color_from_depth[:3, :3].T + color_from_depth[:3, 3]
    h, w = color.shape[:2]
    index, ok = pixel_lookup(project_points(p, intr), w, h)
    ok &= p[:, 2] > 0
    rgb = np.zeros((len(p), 3), np.uint8)
    rgb[ok] = color.reshape(-1, 3)[index[ok]]
    return rgb, ok


# --- frames ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RealSenseFrame:
    """One depth frame as a cloud in the depth camera's optical frame, coloured where it can be."""

    xyz: np.ndarray  # (N, 3) float32, valid depth pixels only (that hit the colour image, if any)
    rgb: np.ndarray | None  # (N, 3) uint8
    timestamp_ns: int  # the frame's timestamp (the SDK's frame.get_timestamp(), in ns)
    received_points: int  # depth pixels, valid or not
    frame_number: int = -1


@dataclass
class StreamSetup:
    """What a recording says about its depth and colour streams."""

    depth: Intrinsics
    depth_units: float
    color: Intrinsics | None = None
    color_from_depth: np.ndarray = field(default_factory=lambda: np.eye(4))


def pair_nearest(
    events: Iterable[tuple[str, int, Any]], has_color: bool, keep: int = 8
) -> Iterator[tuple[Any, Any]]:
    """(kind "depth" / "color", timestamp, item) -> (depth item, the colour item nearest in time, or
    None without colour), depth items in their order. Each stream must come in its own time order;
    the two may interleave loosely (the SDK hands them over from one thread per stream): a depth item
    waits until a colour item at or after its time has arrived, and the last ``keep`` colour items
    are the candidates (ties go to the earlier one). Memory stays bounded for any length."""
    if not has_color:
        for kind, _t, item in events:
            if kind == "depth":
                yield item, None
        return
    colors: deque[tuple[int, Any]] = deque(maxlen=keep)
    pending: deque[tuple[int, Any]] = deque()

    def nearest(t: int) -> Any:
        return min(colors, key=lambda c: (abs(c[0] - t), c[0]))[1] if colors else None

    for kind, t, item in events:
        if kind == "depth":
            if not pending and colors and colors[-1][0] >= t:
                yield item, nearest(t)
            else:
                pending.append((t, item))
            continue
        colors.append((t, item))
        while pending and pending[0][0] <= t:
            td, depth = pending.popleft()
            yield depth, nearest(td)
    for td, depth in pending:
        yield depth, nearest(td)


def occluded_from_color(uv: np.ndarray, valid: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """librealsense's occlusion removal for a colour-mapped cloud (rs.pointcloud's default, the
    monotonic heuristic, horizontal scan): along each depth row the colour column must grow; a point
    whose colour column falls behind the largest one before it in its row is hidden from the colour
    camera, and so is the next valid point after it. ``uv``: every depth pixel's colour-image
    coordinates (H*W, 2); ``valid``: the pixels with depth. Returns the mask of removed pixels."""
    h, w = shape
    u = np.where(valid, uv[:, 0], -np.inf).reshape(h, w)
    before = np.full((h, w), -1.0)  # the SDK starts each row's maximum at -1
    before[:, 1:] = np.maximum(np.maximum.accumulate(u, axis=1)[:, :-1], -1.0)
    occluded = (valid.reshape(h, w) & (u < before)).reshape(-1)
    idx = np.flatnonzero(valid)
    prev_hidden = np.zeros(len(idx), bool)  # the previous valid pixel of the same row was occluded
    same_row = idx[1:] // w == idx[:-1] // w
    prev_hidden[1:] = same_row & occluded[idx[:-1]]
    dilated = np.zeros(h * w, bool)
    dilated[idx[prev_hidden & ~occluded[idx]]] = True
    return occluded | dilated


def _occlusion_applies(color_from_depth: np.ndarray) -> bool:
    """Where the SDK removes occluded points by the horizontal scan (measured): not between streams
    with no baseline; for a colour camera over 1 cm beside the depth camera vertically and not
    horizontally (the L500 layout) the SDK scans columns instead, which is not reproduced here."""
    t = color_from_depth[:3, 3]
    vertical = t[0] < 0.001 and t[1] > 0.01
    return not np.array_equal(color_from_depth, np.eye(4)) and not vertical


def frame_cloud(
    depth: np.ndarray, color: np.ndarray | None, setup: StreamSetup
) -> tuple[np.ndarray, np.ndarray | None]:
    """A Z16 depth image (and its colour frame) -> (xyz float32 in the depth optical frame, rgb):
    what rs.pointcloud mapped to the colour frame gives, occlusion removal included."""
    if depth.shape != (setup.depth.height, setup.depth.width):
        raise BagError(f"depth frame {depth.shape} does not match its intrinsics {setup.depth}")
    xyz, index = deproject(depth, setup.depth, setup.depth_units)
    if color is None or setup.color is None:
        return xyz.astype(np.float32), None
    p = xyz @ setup.color_from_depth[:3, :3].T + setup.color_from_depth[:3, 3]
    uv = project_points(p, setup.color)
    h, w = color.shape[:2]
    lookup, ok = pixel_lookup(uv, w, h)
    if _occlusion_applies(setup.color_from_depth):
        full = np.zeros((depth.size, 2))
        full[index] = uv
        valid = np.zeros(depth.size, bool)
        valid[index] = True
        ok &= ~occluded_from_color(full, valid, depth.shape)[index]
    return xyz[ok].astype(np.float32), color.reshape(-1, 3)[lookup[ok]]


# --- reading: the pure-Python reader ----------------------------------------------------------------


def recording_format(path: str | Path) -> str:
    """'ros1' (a .bag) or 'db3' (sqlite3) by the file's first bytes; BagError for anything else."""
    path = Path(path)
    if not path.is_file():
        what = "a folder (a ROS 2 bag? use source bag)" if path.is_dir() else "missing"
        raise BagError(
            f"RealSense recording {path} does not exist as a file ({what}; a .bag or .db3 is expected)"
        )
    with path.open("rb") as fh:
        head = fh.read(16)
    if head.startswith(b"#ROSBAG V2.0"):
        return "ros1"
    if head.startswith(b"SQLite format 3\x00"):
        return "db3"
    raise BagError(f"cannot read RealSense recording {path}: neither a ROS 1 bag nor a .db3 (sqlite3) file")


STREAM_INFO_MSG = "uint32 fps\nstring encoding\nbool is_recommended\n"
"""realsense_msgs/StreamInfo as librealsense defines it (md5 311d7e24eac31bb87271d041bf70ff7d)."""


def _ros1_typestore():  # noqa: ANN202 - rosbags' Typestore
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg(STREAM_INFO_MSG, "realsense_msgs/msg/StreamInfo"))
    return ts


def _ros2_typestore():  # noqa: ANN202 - rosbags' Typestore
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _ros1_image(raw: bytes | memoryview) -> tuple[int, int, str, np.ndarray]:
    """A ROS 1 sensor_msgs/Image by hand: (seq, stamp ns, encoding, pixels). librealsense writes a few
    bytes after the pixel data, which a strict deserializer refuses ("message size mismatch")."""
    buf = bytes(raw)
    try:
        seq, sec, nsec = struct.unpack_from("<III", buf, 0)
        (n,) = struct.unpack_from("<I", buf, 12)
        off = 16 + n
        height, width, n = struct.unpack_from("<III", buf, off)
        encoding = buf[off + 12 : off + 12 + n].decode()
        off += 12 + n
        bigendian = buf[off]
        step, size = struct.unpack_from("<II", buf, off + 1)
        data = np.frombuffer(buf, np.uint8, size, off + 9)
    except (struct.error, ValueError, UnicodeDecodeError) as exc:
        raise BagError(f"corrupt sensor_msgs/Image ({exc})") from None
    return seq, sec * 10**9 + nsec, encoding, _pixels(data, height, width, step, encoding, bool(bigendian))


def _pixels(data: np.ndarray, h: int, w: int, step: int, encoding: str, bigendian: bool) -> np.ndarray:
    enc = encoding.lower()
    if enc in DEPTH_ENCODINGS:
        dtype = ">u2" if bigendian else "<u2"
        return np.ndarray((h, w), dtype, data, strides=(step, 2)).astype(np.uint16)
    if enc in COLOR_ENCODINGS:
        c = 4 if enc.endswith("a8") else 3
        img = np.ndarray((h, w, c), np.uint8, data, strides=(step, c, 1))
        return np.ascontiguousarray(img[..., list(COLOR_ENCODINGS[enc])])
    raise BagError(f"unsupported image encoding {encoding!r} (Z16 depth, rgb8/bgr8/rgba8/bgra8 colour)")


def _compressed_pixels(fmt: str, data: bytes) -> np.ndarray:
    """A librealsense CompressedImage: '16UC1; compressedDepth png' (12-byte header, 16-bit PNG) or
    '<encoding>; png compressed ...' (the PNG's channels are the original pixel bytes in order)."""
    from PIL import Image

    encoding = fmt.split(";", 1)[0].strip().lower()
    start = data.find(b"\x89PNG") if "compressedDepth" in fmt else 0
    if start < 0:
        raise BagError(f"compressed depth without a PNG ({fmt!r})")
    try:
        img = np.asarray(Image.open(io.BytesIO(data[start:])))
    except Exception as exc:  # PIL raises its own error types for a broken image
        raise BagError(f"cannot decode a {fmt!r} image: {exc}") from None
    if encoding in DEPTH_ENCODINGS:
        if img.ndim != 2:
            raise BagError(f"compressed depth {fmt!r} is not a 16-bit one-channel image")
        return img.astype(np.uint16)
    if encoding in COLOR_ENCODINGS:
        return np.ascontiguousarray(img[..., list(COLOR_ENCODINGS[encoding])])
    raise BagError(f"unsupported compressed image format {fmt!r}")


def _key_values(text: str) -> dict[str, str]:
    """librealsense's 'key=value;key=value' strings (.db3 stream info, intrinsics, metadata)."""
    out = {}
    for part in str(text).split(";"):
        key, sep, value = part.partition("=")
        if sep:
            out[key.strip()] = value.strip()
    return out


def _floats(text: str) -> np.ndarray:
    return np.array([float(x) for x in text.split(",")])


def _ms_to_ns(text: str) -> int:
    return int((Decimal(text) * 10**6).to_integral_value())


def _pose(rotation: np.ndarray, translation: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rotation, translation
    return m


class _Recording:
    """One opened recording: the stream set-up and the images in recording order."""

    setup: StreamSetup
    depth_topic: str
    color_topic: str | None

    def images(self) -> Iterator[tuple[str, int, tuple[int, np.ndarray]]]:
        """(kind, timestamp ns, (frame number, pixels)) in recording order."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


def _pick_streams(path: Path, topics: Iterable[str]) -> tuple[re.Match[str], re.Match[str] | None]:
    images = [m for t in sorted(topics) if (m := IMAGE_TOPIC.match(t))]
    depth = next((m for m in images if m["kind"] == "Depth"), None)
    if depth is None:
        raise BagError(f"{path} has no depth stream (topics: {sorted(topics)})")
    color = next((m for m in images if m["kind"] == "Color"), None)
    return depth, color


def _stream_prefix(m: re.Match[str]) -> str:
    return f"/device_{m['dev']}/sensor_{m['sensor']}/{m['kind']}_{m['index']}"


def _color_from_depth(tfs: dict[str, tuple[str, np.ndarray]], depth: str, color: str) -> np.ndarray:
    """depth -> colour from each stream's (group, group reference -> stream); identity if unknown."""
    if depth in tfs and color in tfs and tfs[depth][0] == tfs[color][0]:
        return tfs[color][1] @ np.linalg.inv(tfs[depth][1])
    return np.eye(4)


class _Ros1Recording(_Recording):
    def __init__(self, path: Path) -> None:
        from rosbags.rosbag1 import Reader

        self.path = path
        self.ts = _ros1_typestore()
        try:
            self.reader = Reader(path)
            self.reader.open()
        except Exception as exc:  # rosbags raises its own error types for corrupt files
            raise BagError(f"cannot read RealSense recording {path}: {exc}") from None
        try:
            self._setup()
        except Exception:
            self.close()
            raise

    def _first(self, topic: str) -> Any | None:
        conns = [c for c in self.reader.connections if c.topic == topic]
        for c, _t, raw in self.reader.messages(connections=conns):
            try:
                return self.ts.deserialize_ros1(raw, c.msgtype)
            except Exception as exc:  # rosbags' own error types for a message it cannot decode
                raise BagError(f"{self.path} {topic}: cannot decode {c.msgtype} ({exc})") from None
        return None

    def _setup(self) -> None:
        topics = {c.topic for c in self.reader.connections}
        depth, color = _pick_streams(self.path, topics)
        self.depth_topic = depth.string
        self.color_topic = color.string if color else None

        def intrinsics(m: re.Match[str]) -> Intrinsics:
            info = self._first(_stream_prefix(m) + "/info/camera_info")
            if info is None:
                raise BagError(f"{self.path} has no camera_info for {m.string}")
            k = np.asarray(info.K, np.float64).reshape(3, 3)
            d = list(np.asarray(info.D, np.float64)[:5]) + [0.0] * max(0, 5 - len(info.D))
            return Intrinsics.from_matrix(
                k, info.width, info.height, distortion_model(info.distortion_model), d
            )

        units_topic = next((t for t in sorted(topics) if (u := DEPTH_UNITS_TOPIC.match(t))
                            and u["sensor"] == depth["sensor"]), None)  # fmt: skip
        units = self._first(units_topic) if units_topic else None
        self.setup = StreamSetup(intrinsics(depth), float(units.data) if units else DEFAULT_DEPTH_UNITS)
        if color is not None:
            from scipy.spatial.transform import Rotation

            tfs = {}
            for t in topics:
                if (m := TF_TOPIC.match(t)) and (tf := self._first(t)) is not None:
                    q, p = tf.rotation, tf.translation
                    rot = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
                    tfs[_stream_prefix(m)] = (m["group"], _pose(rot, (p.x, p.y, p.z)))
            self.setup.color = intrinsics(color)
            self.setup.color_from_depth = _color_from_depth(tfs, _stream_prefix(depth), _stream_prefix(color))

    def images(self) -> Iterator[tuple[str, int, tuple[int, np.ndarray]]]:
        topics = {self.depth_topic: "depth", self.color_topic: "color"}
        conns = [c for c in self.reader.connections if c.topic in topics]
        for c, t, raw in self.reader.messages(connections=conns):
            try:
                seq, stamp, _encoding, pixels = _ros1_image(raw)
            except BagError as exc:
                raise BagError(f"{self.path} {c.topic} at {t} ns: {exc}") from None
            yield topics[c.topic], stamp, (seq, pixels)

    def close(self) -> None:
        self.reader.close()


class _Db3Recording(_Recording):
    """The SDK's ROS 2 recording: one sqlite3 file, read with the standard library and rosbags' CDR."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.ts = _ros2_typestore()
        try:
            self.db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
            rows = self.db.execute("SELECT id, name, type FROM topics").fetchall()
        except sqlite3.Error as exc:
            raise BagError(f"cannot read RealSense recording {path}: {exc}") from None
        self.topics = {name: (tid, typ) for tid, name, typ in rows}
        try:
            self._setup()
        except Exception:
            self.close()
            raise

    def _first(self, topic: str) -> Any | None:
        if topic not in self.topics:
            return None
        tid, typ = self.topics[topic]
        row = self.db.execute(
            "SELECT data FROM messages WHERE topic_id = ? ORDER BY timestamp, id LIMIT 1", (tid,)
        ).fetchone()
        if row is None:
            return None
        try:
            return self.ts.deserialize_cdr(row[0], typ)
        except Exception as exc:  # rosbags' own error types, or a type it does not know
            raise BagError(f"{self.path} {topic}: cannot decode {typ} ({exc})") from None

    def _intrinsics(self, m: re.Match[str]) -> Intrinsics:
        prefix = _stream_prefix(m)
        text = self._first(prefix + "/camera_info")
        if text is not None and text.__msgtype__ == "std_msgs/msg/String":
            kv = _key_values(text.data)
            try:
                coeffs = _floats(kv.get("coeffs", "0,0,0,0,0"))
                size, focal = (int(kv["width"]), int(kv["height"])), (float(kv["fx"]), float(kv["fy"]))
                centre = (float(kv["ppx"]), float(kv["ppy"]))
                return Intrinsics(*size, *focal, *centre, kv.get("model", "None"), coeffs)
            except (KeyError, ValueError) as exc:
                raise BagError(f"{self.path}: unreadable intrinsics {text.data!r} ({exc})") from None
        info = self._first(prefix + "/image/camera_info")
        if info is None:
            raise BagError(f"{self.path} has no intrinsics for {m.string}")
        k = np.asarray(info.k, np.float64).reshape(3, 3)
        d = list(np.asarray(info.d, np.float64)[:5]) + [0.0] * max(0, 5 - len(info.d))
        return Intrinsics.from_matrix(k, info.width, info.height, distortion_model(info.distortion_model), d)

    def _setup(self) -> None:
        depth, color = _pick_streams(self.path, self.topics)
        self.depth_topic = depth.string
        self.color_topic = color.string if color else None
        units_topic = next((t for t in sorted(self.topics) if (u := DEPTH_UNITS_TOPIC.match(t))
                            and u["sensor"] == depth["sensor"]), None)  # fmt: skip
        units = self._first(units_topic) if units_topic else None
        self.setup = StreamSetup(self._intrinsics(depth), float(units.data) if units else DEFAULT_DEPTH_UNITS)
        if color is not None:
            tfs = {}
            for t in self.topics:
                if (m := TF_TOPIC.match(t)) and (tf := self._first(t)) is not None:
                    kv = _key_values(tf.data)
                    rot = _floats(kv["rotation"]).reshape(3, 3).T  # rs2_extrinsics: column-major
                    tfs[_stream_prefix(m)] = (m["group"], _pose(rot, _floats(kv["translation"])))
            self.setup.color = self._intrinsics(color)
            self.setup.color_from_depth = _color_from_depth(tfs, _stream_prefix(depth), _stream_prefix(color))

    def images(self) -> Iterator[tuple[str, int, tuple[int, np.ndarray]]]:
        """An image is emitted when its metadata (frame number, timestamp) arrives after it."""
        kinds: dict[int, tuple[str, str, str]] = {}  # topic id -> (kind, role, msgtype)
        for name, (tid, typ) in self.topics.items():
            for kind, image_topic in (("depth", self.depth_topic), ("color", self.color_topic)):
                if image_topic is None:
                    continue
                if name == image_topic:
                    kinds[tid] = (kind, "image", typ)
                elif name == image_topic.split("/image/data")[0] + "/image/metadata":
                    kinds[tid] = (kind, "metadata", typ)
        marks = ",".join("?" * len(kinds))
        rows = self.db.execute(
            f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
            "ORDER BY timestamp, id",
            tuple(kinds),
        )
        waiting: dict[str, tuple[int, np.ndarray] | None] = {"depth": None, "color": None}
        for tid, t, data in rows:
            kind, role, typ = kinds[tid]
            msg = self.ts.deserialize_cdr(data, typ)
            if role == "image":
                if waiting[kind] is not None:  # no metadata for the previous image: its header stamp
                    stamp, pixels = waiting[kind]  # type: ignore[misc]
                    yield kind, stamp, (-1, pixels)
                waiting[kind] = (
                    msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                    self._decode(msg, t),
                )
            elif waiting[kind] is not None:
                stamp, pixels = waiting[kind]  # type: ignore[misc]
                waiting[kind] = None
                kv = _key_values(msg.data)
                number = int(kv.get("Frame number", -1))
                yield kind, _ms_to_ns(kv["timestamp"]) if "timestamp" in kv else stamp, (number, pixels)
        for kind, item in waiting.items():
            if item is not None:
                yield kind, item[0], (-1, item[1])

    def _decode(self, msg: Any, t: int) -> np.ndarray:
        try:
            if msg.__msgtype__ == "sensor_msgs/msg/CompressedImage":
                return _compressed_pixels(msg.format, bytes(msg.data))
            data, big = np.asarray(msg.data, np.uint8), bool(msg.is_bigendian)
            return _pixels(data, msg.height, msg.width, msg.step, msg.encoding, big)
        except BagError as exc:
            raise BagError(f"{self.path} at {t} ns: {exc}") from None

    def close(self) -> None:
        self.db.close()


def open_recording(path: str | Path) -> _Recording:
    """The recording's stream set-up and images, without librealsense (close() it when done)."""
    path = Path(path)
    return _Ros1Recording(path) if recording_format(path) == "ros1" else _Db3Recording(path)


def is_realsense_recording(path: str | Path) -> bool:
    """Whether ``path`` is a file holding RealSense depth images in the SDK's layout."""
    try:
        open_recording(path).close()
    except BagError:
        return False
    return True


def read_realsense_bag(path: str | Path) -> Iterator[RealSenseFrame]:
    """The recording's depth frames as coloured clouds, in recording order (pure Python: no SDK)."""
    rec = open_recording(path)
    try:
        events = ((kind, t, (t, number, pixels)) for kind, t, (number, pixels) in rec.images())
        for (t, number, depth), colour in pair_nearest(events, rec.setup.color is not None):
            xyz, rgb = frame_cloud(depth, colour[2] if colour is not None else None, rec.setup)
            yield RealSenseFrame(xyz, rgb, t, int(depth.size), number)
    finally:
        rec.close()


# --- writing: a ROS 1 .bag in the SDK's layout --------------------------------------------------------


def write_realsense_bag(
    path: str | Path,
    frames: Sequence[tuple[int, np.ndarray, np.ndarray]],
    k_depth: np.ndarray | Intrinsics,
    k_color: np.ndarray | Intrinsics,
    depth_units: float = DEFAULT_DEPTH_UNITS,
    color_in_depth: np.ndarray | None = None,
    fps: int = 30,
    device_name: str = DEVICE_NAME,
    serial_number: str = DEVICE_SERIAL,
) -> Path:
    """Write (timestamp_ns, Z16 depth (H, W), RGB8 colour (H, W, 3)) frames as a ROS 1 .bag in the
    layout librealsense's recorder writes (file version 4), so the SDK, the RealSense Viewer and
    this module's reader all play it (and Open3D's RSBagReader, which needs the serial number).
    ``color_in_depth``: the colour camera's pose in the depth camera frame (4x4, identity: the
    same viewpoint)."""
    from rosbags.rosbag1 import Writer
    from scipy.spatial.transform import Rotation

    path = Path(path)
    if path.exists():
        raise BagError(f"{path} already exists; a recording is never overwritten")
    if not frames:
        raise BagError("a recording needs at least one frame")
    d_intr = _as_intrinsics(k_depth, frames[0][1].shape)
    c_intr = _as_intrinsics(k_color, frames[0][2].shape)
    color_from_depth = np.linalg.inv(
        np.eye(4) if color_in_depth is None else np.asarray(color_in_depth, float)
    )
    ts = _ros1_typestore()
    T = ts.types

    def header(seq: int, stamp_ns: int, frame_id: str = "") -> object:
        stamp = T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        return T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame_id)

    def camera_info(intr: Intrinsics) -> object:
        roi = T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        return T["sensor_msgs/msg/CameraInfo"](
            header=header(0, 0), height=intr.height, width=intr.width, distortion_model=intr.model,
            D=np.array(intr.coeffs), K=intr.matrix.reshape(9), R=np.zeros(9), P=np.zeros(12), binning_x=0,
            binning_y=0, roi=roi,
        )  # fmt: skip

    def transform(m: np.ndarray) -> object:
        x, y, z, w = Rotation.from_matrix(m[:3, :3]).as_quat()
        return T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=m[0, 3], y=m[1, 3], z=m[2, 3]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        )

    def key_value(key: str, value: str) -> object:
        return T["diagnostic_msgs/msg/KeyValue"](key=key, value=value)

    def image(seq: int, stamp_ns: int, array: np.ndarray, encoding: str) -> object:
        data = np.ascontiguousarray(array)
        return T["sensor_msgs/msg/Image"](
            header=header(seq, stamp_ns, "0"), height=data.shape[0], width=data.shape[1], encoding=encoding,
            is_bigendian=0, step=data.strides[0], data=data.view(np.uint8).reshape(-1),
        )  # fmt: skip

    dev, depth_s, color_s = "/device_0", "/device_0/sensor_0", "/device_0/sensor_1"
    depth_p, color_p = f"{depth_s}/Depth_0", f"{color_s}/Color_0"
    t0 = frames[0][0]
    with Writer(path) as writer:
        conns: dict[str, object] = {}

        def put(topic: str, msgtype: str, msg: object, bag_ns: int) -> None:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], bag_ns, ts.serialize_ros1(msg, msgtype))

        static = 1  # ros::TIME_MIN: the SDK writes the device description there, frames after it
        put("/file_version", "std_msgs/msg/UInt32", T["std_msgs/msg/UInt32"](data=FILE_VERSION), static)
        for key, value in (("Name", device_name), ("Serial Number", serial_number)):
            put(f"{dev}/info", "diagnostic_msgs/msg/KeyValue", key_value(key, value), static)
        for prefix, intr, encoding in ((depth_p, d_intr, "mono16"), (color_p, c_intr, "rgb8")):
            info = T["realsense_msgs/msg/StreamInfo"](fps=fps, encoding=encoding, is_recommended=False)
            put(f"{prefix}/info", "realsense_msgs/msg/StreamInfo", info, static)
            put(f"{prefix}/info/camera_info", "sensor_msgs/msg/CameraInfo", camera_info(intr), static)
        put(f"{depth_s}/info", "diagnostic_msgs/msg/KeyValue", key_value("Name", "Stereo Module"), static)
        units = T["std_msgs/msg/Float32"](data=float(depth_units))
        put(f"{depth_s}/option/Depth_Units/value", "std_msgs/msg/Float32", units, static)
        about = T["std_msgs/msg/String"](data="Number of meters represented by a single depth unit")
        put(f"{depth_s}/option/Depth_Units/description", "std_msgs/msg/String", about, static)
        put(f"{color_s}/info", "diagnostic_msgs/msg/KeyValue", key_value("Name", "RGB Camera"), static)
        put(f"{depth_p}/tf/0", "geometry_msgs/msg/Transform", transform(np.eye(4)), static)
        put(f"{color_p}/tf/0", "geometry_msgs/msg/Transform", transform(color_from_depth), static)
        for seq, (stamp_ns, depth, color) in enumerate(frames):
            bag_ns = (
                static + 1000 + max(0, stamp_ns - t0)
            )  # after the description: else a 1-frame file plays none
            for prefix, array, encoding in (
                (depth_p, depth.astype("<u2"), "mono16"),
                (color_p, color, "rgb8"),
            ):
                put(
                    f"{prefix}/image/data",
                    "sensor_msgs/msg/Image",
                    image(seq, stamp_ns, array, encoding),
                    bag_ns,
                )
                for key, value in (
                    ("system_time", f"{stamp_ns / 1e6:.6f}"),
                    ("timestamp_domain", "System Time"),
                ):
                    put(
                        f"{prefix}/image/metadata",
                        "diagnostic_msgs/msg/KeyValue",
                        key_value(key, value),
                        bag_ns,
                    )
    return path
