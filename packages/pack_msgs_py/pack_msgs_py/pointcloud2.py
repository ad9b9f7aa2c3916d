"""Vectorised codecs between numpy arrays and sensor_msgs/PointCloud2.

The encoder writes one canonical layout (x, y, z, rgb, extra float32 fields, packed, little
endian, height 1). The decoder reads whatever a driver sends: any field order, offsets,
point_step, row_step padding, byte order, numeric type and organized (height > 1) clouds.
Both run as a handful of numpy operations over one buffer; a per-point Python loop (or the
message's checked list setter) costs hundreds of milliseconds for a 10k-point cloud.

``encode_cloud``/``decode_cloud`` are ROS-free; the ROS message classes are imported only in
``cloud_to_msg``/``msg_to_cloud``.
"""

from __future__ import annotations

import array
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

from .names import BOX_FRAME
from .stamps import StampLike, time_msg_to_tuple, to_time_msg

if TYPE_CHECKING:
    from sensor_msgs.msg import PointCloud2

__all__ = [
    "Cloud",
    "CloudFormatError",
    "FieldSpec",
    "cloud_to_msg",
    "decode_cloud",
    "encode_cloud",
    "msg_to_cloud",
    "pack_rgb",
    "unpack_rgb",
]

# sensor_msgs/PointField datatype constants (fixed by the message definition).
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)

_DATATYPE_DTYPE: dict[int, str] = {
    INT8: "i1",
    UINT8: "u1",
    INT16: "i2",
    UINT16: "u2",
    INT32: "i4",
    UINT32: "u4",
    FLOAT32: "f4",
    FLOAT64: "f8",
}
_DATATYPE_NAME: dict[int, str] = {
    INT8: "INT8",
    UINT8: "UINT8",
    INT16: "INT16",
    UINT16: "UINT16",
    INT32: "INT32",
    UINT32: "UINT32",
    FLOAT32: "FLOAT32",
    FLOAT64: "FLOAT64",
}
_RGB_DATATYPES = (FLOAT32, UINT32, INT32)  # 4-byte containers of the packed 0x00RRGGBB word
_RGB_NAMES = ("rgb", "rgba")
_RESERVED = ("x", "y", "z", *_RGB_NAMES)
_ZERO_BYTE = array.array("B", [0])
_XYZ_RECORD = np.dtype((np.void, 12))  # x, y, z float32, copied as one unit


class CloudFormatError(ValueError):
    """A cloud cannot be encoded or decoded as asked; the message names the problem."""


class FieldSpec(NamedTuple):
    """ROS-free twin of sensor_msgs/PointField (same attribute names, so both are accepted)."""

    name: str
    offset: int
    datatype: int
    count: int = 1


class _FieldLike(Protocol):
    name: str
    offset: int
    datatype: int
    count: int


@dataclass(frozen=True, eq=False)
class Cloud:
    """A decoded cloud: only finite points, each array row-aligned with ``xyz``."""

    xyz: np.ndarray
    """(N, 3) float32."""
    rgb: np.ndarray | None = None
    """(N, 3) uint8, or None when the cloud has no rgb/rgba field."""
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    """Requested extra fields, each (N,) float32."""
    frame_id: str = ""
    stamp: tuple[int, int] = (0, 0)
    """(sec, nanosec) of the header stamp."""

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


# --- rgb -------------------------------------------------------------------------------------


def _rgb_to_uint8(rgb: Any, n: int | None = None) -> np.ndarray:
    """Validate rgb as (N, 3) uint8 or float in [0, 1] and return uint8 (floats rounded)."""
    arr = np.asarray(rgb)
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(N, 3)"
        raise CloudFormatError(f"rgb must have shape {want}, got {arr.shape}")
    if arr.dtype == np.uint8:
        return arr
    if np.issubdtype(arr.dtype, np.floating):
        if arr.size and not (np.isfinite(arr).all() and arr.min() >= 0.0 and arr.max() <= 1.0):
            raise CloudFormatError("float rgb must be finite and in [0, 1]")
        return np.rint(arr * 255.0).astype(np.uint8)
    if np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_:
        if arr.size and (arr.min() < 0 or arr.max() > 255):
            raise CloudFormatError("integer rgb must be in [0, 255]")
        return arr.astype(np.uint8)
    raise CloudFormatError(f"rgb must be uint8 or float in [0, 1], got dtype {arr.dtype}")


def pack_rgb(rgb: Any) -> np.ndarray:
    """(N, 3) colours -> (N,) float32 holding the bits of (r << 16) | (g << 8) | b.

    That is the word RViz's RGB8 transformer and PCL read from a FLOAT32 ``rgb`` field.
    """
    return _packed_words(_rgb_to_uint8(rgb)).view(np.float32)


def _packed_words(c: np.ndarray) -> np.ndarray:
    """Validated (N, 3) uint8 -> (N,) uint32 words, built in place (three passes, one array)."""
    word = c[:, 0].astype(np.uint32)
    word <<= 8
    word |= c[:, 1]
    word <<= 8
    word |= c[:, 2]
    return word


def unpack_rgb(packed: Any) -> np.ndarray:
    """(N,) packed words (float32 bits or any unsigned/signed integer) -> (N, 3) uint8.

    The top byte (alpha of an ``rgba`` field) is ignored.
    """
    arr = np.asarray(packed)
    if arr.dtype.kind == "f":
        if arr.dtype.itemsize != 4:
            raise CloudFormatError(f"packed float rgb must be float32, got {arr.dtype}")
        word = arr.astype(np.float32, copy=False).view(np.uint32)
    elif arr.dtype.kind in "iu":
        word = arr.astype(np.uint32, copy=False)
    else:
        raise CloudFormatError(f"packed rgb must be float32 or integer, got {arr.dtype}")
    out = np.empty(word.shape + (3,), dtype=np.uint8)
    out[..., 0] = word >> 16  # assignment keeps the low byte
    out[..., 1] = word >> 8
    out[..., 2] = word
    return out


# --- encode ----------------------------------------------------------------------------------


def _encode_array(
    xyz: Any,
    rgb: Any = None,
    extra_fields: Mapping[str, Any] | None = None,
    for_message: bool = False,
) -> tuple[list[FieldSpec], np.ndarray, array.array | None]:
    """Validate the inputs and fill ONE structured array in the canonical layout.

    With for_message the array lives in an array('B'), the type PointCloud2.data keeps as given:
    the message's bytes are written in place (no copy, one allocation less: at 10k points the
    allocator's page faults cost as much as the copy).
    """
    points = np.asarray(xyz)
    if points.ndim != 2 or points.shape[1] != 3:
        raise CloudFormatError(f"xyz must have shape (N, 3), got {points.shape}")
    if not (np.issubdtype(points.dtype, np.floating) or np.issubdtype(points.dtype, np.integer)):
        raise CloudFormatError(f"xyz must be numeric, got dtype {points.dtype}")
    n = points.shape[0]

    names: list[str] = ["x", "y", "z"]
    colours = None
    if rgb is not None:
        names.append("rgb")
        colours = _rgb_to_uint8(rgb, n)
    extras: list[np.ndarray] = []
    for name, values in (extra_fields or {}).items():
        if not isinstance(name, str) or not name:
            raise CloudFormatError(f"extra field names must be non-empty strings, got {name!r}")
        if name in _RESERVED:
            raise CloudFormatError(f"extra field name {name!r} clashes with a standard field")
        col = np.asarray(values)
        if col.shape != (n,):
            raise CloudFormatError(f"extra field {name!r} must have shape ({n},), got {col.shape}")
        if not (np.issubdtype(col.dtype, np.number) or col.dtype == np.bool_):
            raise CloudFormatError(f"extra field {name!r} must be numeric, got dtype {col.dtype}")
        names.append(name)
        extras.append(col)

    specs, record = _canonical_layout(tuple(names))
    storage = None
    if for_message and n:
        storage = _ZERO_BYTE * (n * record.itemsize)  # zeroed, so the rgb word's top byte is 0
        buf = np.frombuffer(storage, dtype=record)
    else:
        buf = np.empty(n, dtype=record)
    # Write through a float32 (N, k) view of the same memory, by columns (a strided copy per column
    # is faster than one (N, 3) block copy) or x, y, z as records. The packed rgb word 0x00RRGGBB is little
    # endian: its bytes b, g, r, 0 are stored straight from the colour columns.
    k = len(names)
    flat = buf.view(np.dtype("<f4")).reshape(n, k)
    if points.dtype == np.dtype("<f4") and points.flags.c_contiguous:
        # x, y, z as one 12-byte record per point: a third of the time of three column copies.
        np.ndarray((n,), dtype=_XYZ_RECORD, buffer=buf, strides=(record.itemsize,))[...] = points.view(
            _XYZ_RECORD
        ).reshape(n)
    else:
        for i in range(3):
            flat[:, i] = points[:, i]
    first_extra = 3
    if colours is not None:
        word = buf.view(np.uint8).reshape(n, 4 * k)[:, 12:16]
        word[:, 0], word[:, 1], word[:, 2] = colours[:, 2], colours[:, 1], colours[:, 0]
        if storage is None:
            word[:, 3] = 0
        first_extra = 4
    for i, col in enumerate(extras, first_extra):
        flat[:, i] = col
    return list(specs), buf, storage


@lru_cache(maxsize=32)
def _canonical_layout(names: tuple[str, ...]) -> tuple[tuple[FieldSpec, ...], np.dtype]:
    """Fields and record dtype of the canonical layout for these field names (made once)."""
    specs = tuple(FieldSpec(name, 4 * i, FLOAT32, 1) for i, name in enumerate(names))
    return specs, np.dtype({"names": list(names), "formats": ["<f4"] * len(names)})


def _all_finite_xyz(points: np.ndarray, buf: np.ndarray, k: int) -> bool:
    """Whether every stored x, y, z is finite (what is_dense promises), in one contiguous pass."""
    if points.dtype == np.float32:  # stored as given
        return bool(np.isfinite(points).all())
    if np.issubdtype(points.dtype, np.integer):
        return True
    return bool(np.isfinite(buf.view(np.dtype("<f4")).reshape(len(buf), k)[:, :3]).all())


def encode_cloud(
    xyz: Any,
    rgb: Any = None,
    extra_fields: Mapping[str, Any] | None = None,
) -> tuple[list[FieldSpec], int, bytes]:
    """Pack points into the canonical layout: (fields, point_step, little-endian data bytes).

    Layout: x, y, z FLOAT32 at 0, 4, 8; rgb FLOAT32 at 12 when given; then each extra field as
    FLOAT32 in mapping order. rgb is (N, 3) uint8 or float in [0, 1] (rounded to uint8).
    Non-finite points are kept as they are: dropping them is the reader's job.
    """
    fields, buf, _ = _encode_array(xyz, rgb, extra_fields)
    return fields, buf.dtype.itemsize, buf.tobytes()


def cloud_to_msg(
    xyz: Any,
    rgb: Any = None,
    extra_fields: Mapping[str, Any] | None = None,
    frame_id: str = BOX_FRAME,
    stamp: StampLike = None,
) -> PointCloud2:
    """Build an unorganized PointCloud2 (height 1) from numpy arrays in one vectorised copy.

    ``is_dense`` is True only when every xyz is finite, as RViz and PCL expect.
    """
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import Header

    fields, buf, data = _encode_array(xyz, rgb, extra_fields, for_message=True)
    n = buf.shape[0]
    msg = PointCloud2()
    msg.header = Header(frame_id=frame_id, stamp=to_time_msg(stamp))
    msg.height = 1
    msg.width = n
    msg.fields = [
        PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in fields
    ]
    msg.is_bigendian = False
    msg.point_step = buf.dtype.itemsize
    msg.row_step = buf.dtype.itemsize * n
    msg.data = data if data is not None else array.array("B")  # the setter keeps an array('B') as is
    msg.is_dense = _all_finite_xyz(np.asarray(xyz), buf, len(fields))
    return msg


# --- decode ----------------------------------------------------------------------------------


def _find(fields: Sequence[_FieldLike], name: str) -> _FieldLike | None:
    for f in fields:
        if f.name == name:
            return f
    return None


def _field_dtype(f: _FieldLike, point_step: int, byteorder: str, as_type: str | None = None) -> np.dtype:
    """numpy dtype of one field, checked against the datatype table and point_step."""
    code = _DATATYPE_DTYPE.get(int(f.datatype))
    if code is None:
        raise CloudFormatError(f"field {f.name!r} has unsupported datatype {f.datatype}")
    dt = np.dtype(byteorder + (as_type or code))
    if int(f.offset) < 0 or int(f.offset) + dt.itemsize > point_step:
        raise CloudFormatError(
            f"point_step {point_step} too small for field {f.name!r} "
            f"({_DATATYPE_NAME[int(f.datatype)]} at offset {f.offset})"
        )
    return dt


def _check_no_overlap(wanted: dict[str, tuple[int, np.dtype]]) -> None:
    """Fields read from one point must not share bytes: a FLOAT64 ``x`` over ``y`` would decode
    into numbers that look like coordinates."""
    spans = sorted((offset, offset + dt.itemsize, name.lstrip("\0")) for name, (offset, dt) in wanted.items())
    for (_, end, a), (start, _, b) in zip(spans, spans[1:]):
        if start < end:
            raise CloudFormatError(f"fields {a!r} and {b!r} overlap (bytes {start}..{end - 1} of each point)")


@lru_cache(maxsize=64)
def _layout(
    fields: tuple[FieldSpec, ...],
    point_step: int,
    is_bigendian: bool,
    read_fields: tuple[str, ...],
    require_rgb: bool,
) -> tuple[list[str], np.dtype, str | None, int | None]:
    """The fields to read as (keys, one structured record dtype, the rgb key or None, the offset of
    x when x, y, z are little-endian float32 side by side, else None); checked once per layout (a
    driver sends the same layout every frame, and this is a third of a 10k decode)."""
    byteorder = ">" if is_bigendian else "<"
    # Collect the fields to read: name -> (offset, dtype). Duplicated names: the first wins.
    wanted: dict[str, tuple[int, np.dtype]] = {}
    for axis in ("x", "y", "z"):
        f = _find(fields, axis)
        if f is None:
            present = [f.name for f in fields]
            raise CloudFormatError(f"cloud has no {axis!r} field (fields: {present})")
        wanted[axis] = (int(f.offset), _field_dtype(f, point_step, byteorder))
    rgb_name: str | None = None
    for name in _RGB_NAMES:
        f = _find(fields, name)
        if f is not None:
            if int(f.datatype) not in _RGB_DATATYPES:
                raise CloudFormatError(
                    f"field {name!r} has datatype {_DATATYPE_NAME.get(int(f.datatype), f.datatype)}; "
                    "expected FLOAT32 or UINT32 holding packed 0x00RRGGBB"
                )
            rgb_name = "\0" + name  # private key: may also be requested as a plain extra field
            wanted[rgb_name] = (int(f.offset), _field_dtype(f, point_step, byteorder, "u4"))
            break
    if rgb_name is None and require_rgb:
        raise CloudFormatError(f"cloud has no 'rgb' or 'rgba' field (fields: {[f.name for f in fields]})")
    for name in read_fields:
        if name in wanted:
            continue
        f = _find(fields, name)
        if f is None:
            raise CloudFormatError(
                f"cloud has no requested field {name!r} (fields: {[f.name for f in fields]})"
            )
        wanted[name] = (int(f.offset), _field_dtype(f, point_step, byteorder))
    _check_no_overlap(wanted)
    keys = list(wanted)
    record = np.dtype(
        {
            "names": [f"f{i}" for i in range(len(keys))],
            "formats": [wanted[k][1] for k in keys],
            "offsets": [wanted[k][0] for k in keys],
            "itemsize": point_step,
        }
    )
    x_at = wanted["x"][0]
    side_by_side = all(wanted[a] == (x_at + 4 * i, np.dtype("<f4")) for i, a in enumerate("xyz"))
    return keys, record, rgb_name, x_at if side_by_side else None


def decode_cloud(
    fields: Sequence[_FieldLike],
    point_step: int,
    row_step: int,
    height: int,
    width: int,
    is_bigendian: bool,
    data: Any,
    *,
    read_fields: Sequence[str] = (),
    require_rgb: bool = False,
    frame_id: str = "",
    stamp: tuple[int, int] = (0, 0),
) -> Cloud:
    """Decode raw PointCloud2 parts into a Cloud of finite points (organized clouds flattened).

    ``fields`` may be sensor_msgs/PointField or FieldSpec items. xyz may be of any numeric
    datatype; rgb (or rgba) must be a 4-byte FLOAT32/UINT32/INT32 word; each name in
    ``read_fields`` is returned as float32.
    """
    point_step, row_step, height, width = int(point_step), int(row_step), int(height), int(width)
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data.view(np.uint8)
    if buf.ndim != 1:
        buf = buf.reshape(-1)
    if buf.size != height * row_step:
        raise CloudFormatError(
            f"data length {buf.size} != height*row_step = {height}*{row_step} = {height * row_step}"
        )
    n = height * width
    if n and row_step < width * point_step:
        raise CloudFormatError(f"row_step {row_step} < width*point_step = {width}*{point_step}")
    layout = tuple(FieldSpec(str(f.name), int(f.offset), int(f.datatype), int(f.count)) for f in fields)
    keys, record, rgb_name, xyz_at = _layout(
        layout, point_step, bool(is_bigendian), tuple(read_fields), require_rgb
    )

    if n == 0:
        return Cloud(
            xyz=np.empty((0, 3), np.float32),
            rgb=np.empty((0, 3), np.uint8) if rgb_name else None,
            fields={name: np.empty(0, np.float32) for name in read_fields},
            frame_id=frame_id,
            stamp=stamp,
        )

    # A strided view over the message bytes: row padding is skipped, nothing is copied yet.
    points = np.ndarray((height, width), dtype=record, buffer=buf, strides=(row_step, point_step))
    col = {k: points[f"f{i}"] for i, k in enumerate(keys)}

    # One strided copy of the x, y, z records (or per column), then the finite test on the
    # contiguous result: one isfinite pass, and only for clouds that have non-finite points a
    # per-column combination (isfinite(...).all(axis=1) is ten times slower).
    if xyz_at is not None:  # x, y, z float32 side by side: one 12-byte record per point
        xyz = np.empty((height, width), dtype=_XYZ_RECORD)
        xyz[...] = np.ndarray(
            (height, width), dtype=_XYZ_RECORD, buffer=buf, offset=xyz_at, strides=(row_step, point_step)
        )
        xyz = xyz.view(np.float32).reshape(n, 3)
    else:
        xyz = np.empty((height, width, 3), dtype=np.float32)
        xyz[..., 0] = col["x"]
        xyz[..., 1] = col["y"]
        xyz[..., 2] = col["z"]
        xyz = xyz.reshape(n, 3)
    finite = np.isfinite(xyz)
    keep: np.ndarray | None = None
    if not finite.all():
        keep = np.flatnonzero(finite[:, 0] & finite[:, 1] & finite[:, 2])
        xyz = xyz.take(keep, axis=0)  # take with indices: ten times a boolean mask on (N, 3)

    def column(key: str, dtype: Any) -> np.ndarray:
        values = col[key]
        if keep is not None:
            return values.reshape(n).take(keep).astype(dtype, copy=False)
        return np.ascontiguousarray(values, dtype=dtype).reshape(n)

    rgb = unpack_rgb(column(rgb_name, np.uint32)) if rgb_name else None
    extras = {name: column(name, np.float32) for name in read_fields}
    return Cloud(xyz=xyz, rgb=rgb, fields=extras, frame_id=frame_id, stamp=stamp)


def msg_to_cloud(msg: PointCloud2, fields: Sequence[str] = (), require_rgb: bool = False) -> Cloud:
    """Decode a PointCloud2 of any layout into a Cloud (see ``decode_cloud``)."""
    if isinstance(fields, str):
        raise TypeError("fields must be a sequence of field names, not a single string")
    return decode_cloud(
        msg.fields,
        msg.point_step,
        msg.row_step,
        msg.height,
        msg.width,
        msg.is_bigendian,
        msg.data,
        read_fields=fields,
        require_rgb=require_rgb,
        frame_id=msg.header.frame_id,
        stamp=time_msg_to_tuple(msg.header.stamp),
    )
