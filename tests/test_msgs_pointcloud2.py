"""PointCloud2 codec: exact round trips, foreign layouts built by hand, and precise errors.

The foreign clouds are assembled here from numpy structured dtypes with explicit offsets, not
with the encoder under test, so a layout assumption shared by encoder and decoder cannot hide.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from pack_msgs_py import (
    BOX_FRAME,
    CloudFormatError,
    FieldSpec,
    cloud_to_msg,
    decode_cloud,
    encode_cloud,
    msg_to_cloud,
    pack_rgb,
    unpack_rgb,
)

F32, F64, U32, I16, U8 = (
    PointField.FLOAT32,
    PointField.FLOAT64,
    PointField.UINT32,
    PointField.INT16,
    PointField.UINT8,
)


def _random_cloud(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-0.4, 0.4, size=(n, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
    affordance = rng.random(n, dtype=np.float32)
    return xyz, rgb, affordance


def _word(rgb: np.ndarray, alpha: int = 0) -> np.ndarray:
    """Packed 0xAARRGGBB words computed independently of pack_rgb."""
    c = rgb.astype(np.uint32)
    return (np.uint32(alpha) << 24) | (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]


def _foreign_msg(
    fields: list[tuple[str, int, int]],
    records: np.ndarray,
    *,
    height: int = 1,
    row_pad: int = 0,
    is_bigendian: bool = False,
    frame_id: str = "camera_depth_optical_frame",
) -> PointCloud2:
    """A PointCloud2 as a driver would send it: ``records`` is a (height*width,) structured array."""
    point_step = records.dtype.itemsize
    width = records.size // height
    rows = records.view(np.uint8).reshape(height, width * point_step)
    padded = np.zeros((height, width * point_step + row_pad), dtype=np.uint8)
    padded[:, : width * point_step] = rows
    padded[:, width * point_step :] = 0xEE  # garbage in the padding must be ignored
    msg = PointCloud2()
    msg.header = Header(frame_id=frame_id)
    msg.height, msg.width = height, width
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=1) for n, o, d in fields]
    msg.is_bigendian = is_bigendian
    msg.point_step = point_step
    msg.row_step = width * point_step + row_pad
    msg.data = padded.tobytes()
    msg.is_dense = False
    return msg


# --- canonical round trip --------------------------------------------------------------------


def test_round_trip_is_exact_with_rgb_and_extra_field() -> None:
    xyz, rgb, affordance = _random_cloud(1000)
    msg = cloud_to_msg(xyz, rgb, {"affordance": affordance}, frame_id="box", stamp=(12, 345))

    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        ("x", 0, F32, 1),
        ("y", 4, F32, 1),
        ("z", 8, F32, 1),
        ("rgb", 12, F32, 1),
        ("affordance", 16, F32, 1),
    ]
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 1000, 20, 20000)
    assert len(msg.data) == 20000 and not msg.is_bigendian and msg.is_dense

    cloud = msg_to_cloud(msg, fields=("affordance",), require_rgb=True)
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.shape == (1000, 3)
    assert np.array_equal(cloud.xyz, xyz)
    assert cloud.rgb is not None and cloud.rgb.dtype == np.uint8
    assert np.array_equal(cloud.rgb, rgb)
    assert cloud.fields["affordance"].dtype == np.float32
    assert np.array_equal(cloud.fields["affordance"], affordance)
    assert cloud.frame_id == "box" and cloud.stamp == (12, 345) and len(cloud) == 1000


def test_round_trip_survives_rclpy_serialization() -> None:
    xyz, rgb, affordance = _random_cloud(500, seed=3)
    raw = serialize_message(cloud_to_msg(xyz, rgb, {"affordance": affordance}))
    cloud = msg_to_cloud(deserialize_message(raw, PointCloud2), fields=("affordance",))
    assert np.array_equal(cloud.xyz, xyz)
    assert np.array_equal(cloud.rgb, rgb)
    assert np.array_equal(cloud.fields["affordance"], affordance)
    assert cloud.frame_id == BOX_FRAME


def test_xyz_only_cloud_has_no_rgb_and_float64_input_is_narrowed() -> None:
    xyz = np.array([[0.1, 0.2, 0.3], [-1.0, 2.5, 1e-3]], dtype=np.float64)
    msg = cloud_to_msg(xyz)
    assert [f.name for f in msg.fields] == ["x", "y", "z"] and msg.point_step == 12
    cloud = msg_to_cloud(msg)
    assert cloud.rgb is None and cloud.fields == {}
    assert np.array_equal(cloud.xyz, xyz.astype(np.float32))


def test_float_rgb_is_rounded_to_uint8() -> None:
    xyz = np.zeros((2, 3), np.float32)
    rgb = np.array([[0.0, 1.0, 0.25], [0.6, 0.002, 0.998]])
    cloud = msg_to_cloud(cloud_to_msg(xyz, rgb))
    assert cloud.rgb.tolist() == [[0, 255, 64], [153, 1, 254]]


def test_non_finite_points_make_cloud_not_dense_and_are_dropped_on_decode() -> None:
    xyz, rgb, affordance = _random_cloud(6)
    xyz[1, 0] = np.nan
    xyz[4, 2] = np.inf
    msg = cloud_to_msg(xyz, rgb, {"affordance": affordance})
    assert msg.is_dense is False and msg.width == 6  # encoder keeps the caller's points
    cloud = msg_to_cloud(msg, fields=("affordance",))
    keep = [0, 2, 3, 5]
    assert np.array_equal(cloud.xyz, xyz[keep])
    assert np.array_equal(cloud.rgb, rgb[keep])
    assert np.array_equal(cloud.fields["affordance"], affordance[keep])


def test_encoded_bytes_equal_an_independent_build_of_the_layout() -> None:
    """The encoder writes rgb as bytes (b, g, r, 0): the word, its zero top byte included, and every
    other field must equal a structured-dtype build, in both the message and the bytes paths."""
    xyz, rgb, affordance = _random_cloud(300, seed=12)
    dt = np.dtype(
        {"names": ["x", "y", "z", "rgb", "affordance"], "formats": ["<f4", "<f4", "<f4", "<u4", "<f4"]}
    )
    want = np.zeros(300, dt)
    want["x"], want["y"], want["z"] = xyz.T
    want["rgb"] = _word(rgb)
    want["affordance"] = affordance
    assert bytes(cloud_to_msg(xyz, rgb, {"affordance": affordance}).data) == want.tobytes()
    assert encode_cloud(xyz, rgb, {"affordance": affordance})[2] == want.tobytes()
    assert encode_cloud(xyz)[2] == np.ascontiguousarray(xyz).tobytes()


def test_is_dense_looks_at_the_stored_float32_values() -> None:
    big = np.array([[0.0, 0.0, 1e39], [0.1, 0.2, 0.3]])  # finite float64, inf once stored as float32
    assert cloud_to_msg(big).is_dense is False
    assert cloud_to_msg(big[1:]).is_dense is True
    assert cloud_to_msg(np.array([[1, 2, 3]], np.int16)).is_dense is True


def test_layouts_are_checked_per_request() -> None:
    """Parsed layouts are reused, but what a call asks for (rgb required, extra fields) still counts."""
    xyz = _random_cloud(10)[0]
    msg = cloud_to_msg(xyz, None, {"affordance": np.zeros(10)})
    assert msg_to_cloud(msg).rgb is None
    with pytest.raises(CloudFormatError, match="no 'rgb' or 'rgba' field"):
        msg_to_cloud(msg, require_rgb=True)
    with pytest.raises(CloudFormatError, match="no requested field 'intensity'"):
        msg_to_cloud(msg, fields=("intensity",))
    assert np.array_equal(msg_to_cloud(msg, fields=("affordance",)).fields["affordance"], np.zeros(10))


def test_empty_cloud_round_trips() -> None:
    msg = cloud_to_msg(np.empty((0, 3)), np.empty((0, 3), np.uint8), {"affordance": np.empty(0)})
    assert msg.width == 0 and len(msg.data) == 0 and msg.is_dense
    cloud = msg_to_cloud(msg, fields=("affordance",), require_rgb=True)
    assert (
        cloud.xyz.shape == (0, 3) and cloud.rgb.shape == (0, 3) and cloud.fields["affordance"].shape == (0,)
    )


def test_encode_cloud_and_decode_cloud_work_without_messages() -> None:
    xyz, rgb, affordance = _random_cloud(50, seed=9)
    fields, point_step, data = encode_cloud(xyz, rgb, {"affordance": affordance})
    assert fields[3] == FieldSpec("rgb", 12, F32, 1) and point_step == 20 and len(data) == 1000
    cloud = decode_cloud(fields, point_step, point_step * 50, 1, 50, False, data, read_fields=["affordance"])
    assert np.array_equal(cloud.xyz, xyz) and np.array_equal(cloud.rgb, rgb)
    assert np.array_equal(cloud.fields["affordance"], affordance)


# --- foreign layouts ---------------------------------------------------------------------------


def test_realsense_layout_point_step_20_rgb_at_16() -> None:
    xyz, rgb, _ = _random_cloud(40, seed=1)
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "rgb"],
            "formats": ["<f4", "<f4", "<f4", "<u4"],
            "offsets": [0, 4, 8, 16],
            "itemsize": 20,
        }
    )
    rec = np.zeros(40, dt)
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["rgb"] = _word(rgb)
    msg = _foreign_msg([("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("rgb", 16, F32)], rec)

    cloud = msg_to_cloud(msg, require_rgb=True)
    assert np.array_equal(cloud.xyz, xyz)
    assert np.array_equal(cloud.rgb, rgb)
    assert cloud.frame_id == "camera_depth_optical_frame"


def test_pcl_layout_point_step_32_with_rgba_and_alpha_ignored() -> None:
    xyz, rgb, _ = _random_cloud(25, seed=2)
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "rgba"],
            "formats": ["<f4", "<f4", "<f4", "<u4"],
            "offsets": [0, 4, 8, 16],
            "itemsize": 32,
        }
    )
    rec = np.zeros(25, dt)
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["rgba"] = _word(rgb, alpha=0xFF)
    msg = _foreign_msg([("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("rgba", 16, U32)], rec)

    cloud = msg_to_cloud(msg, require_rgb=True)
    assert np.array_equal(cloud.xyz, xyz)
    assert np.array_equal(cloud.rgb, rgb)


def test_big_endian_cloud_with_shuffled_field_order() -> None:
    xyz, rgb, affordance = _random_cloud(30, seed=4)
    dt = np.dtype(
        {
            "names": ["affordance", "rgb", "z", "y", "x"],
            "formats": [">f4", ">u4", ">f4", ">f4", ">f4"],
            "offsets": [0, 4, 8, 12, 16],
            "itemsize": 24,
        }
    )
    rec = np.zeros(30, dt)
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["rgb"] = _word(rgb)
    rec["affordance"] = affordance
    fields = [("affordance", 0, F32), ("rgb", 4, U32), ("z", 8, F32), ("y", 12, F32), ("x", 16, F32)]
    msg = _foreign_msg(fields, rec, is_bigendian=True)

    cloud = msg_to_cloud(msg, fields=["affordance"], require_rgb=True)
    assert np.array_equal(cloud.xyz, xyz)
    assert np.array_equal(cloud.rgb, rgb)
    assert np.array_equal(cloud.fields["affordance"], affordance)


def test_float64_xyz_and_int16_extra_field_are_read_as_float32() -> None:
    rng = np.random.default_rng(5)
    xyz = rng.uniform(-2, 2, size=(20, 3))
    intensity = rng.integers(-300, 300, size=20).astype(np.int16)
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "intensity"],
            "formats": ["<f8", "<f8", "<f8", "<i2"],
            "offsets": [0, 8, 16, 24],
            "itemsize": 32,
        }
    )
    rec = np.zeros(20, dt)
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["intensity"] = intensity
    msg = _foreign_msg([("x", 0, F64), ("y", 8, F64), ("z", 16, F64), ("intensity", 24, I16)], rec)

    cloud = msg_to_cloud(msg, fields=("intensity",))
    assert cloud.xyz.dtype == np.float32 and cloud.rgb is None
    assert np.array_equal(cloud.xyz, xyz.astype(np.float32))
    assert cloud.fields["intensity"].dtype == np.float32
    assert np.array_equal(cloud.fields["intensity"], intensity.astype(np.float32))


def test_organized_cloud_with_row_padding_and_nans_is_flattened_and_filtered() -> None:
    height, width = 3, 4
    xyz, rgb, affordance = _random_cloud(height * width, seed=6)
    xyz[1] = np.nan  # a whole invalid pixel, as an ordered depth cloud has
    xyz[6, 1] = np.nan
    xyz[11, 2] = -np.inf
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "rgb", "affordance"],
            "formats": ["<f4"] * 3 + ["<u4", "<f4"],
            "offsets": [0, 4, 8, 16, 20],
            "itemsize": 24,
        }
    )
    rec = np.zeros(height * width, dt)
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["rgb"] = _word(rgb)
    rec["affordance"] = affordance
    fields = [("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("rgb", 16, F32), ("affordance", 20, F32)]
    msg = _foreign_msg(fields, rec, height=height, row_pad=8)
    assert msg.row_step == width * 24 + 8

    cloud = msg_to_cloud(msg, fields=("affordance",), require_rgb=True)
    keep = [i for i in range(12) if i not in (1, 6, 11)]
    assert np.array_equal(cloud.xyz, xyz[keep])
    assert np.array_equal(cloud.rgb, rgb[keep])
    assert np.array_equal(cloud.fields["affordance"], affordance[keep])


# --- rgb helpers -------------------------------------------------------------------------------


def test_pack_and_unpack_rgb() -> None:
    rgb = np.array([[255, 128, 1], [0, 0, 0], [17, 34, 51]], dtype=np.uint8)
    packed = pack_rgb(rgb)
    assert packed.dtype == np.float32
    assert packed.view(np.uint32).tolist() == [0xFF8001, 0, 0x112233]
    assert np.array_equal(unpack_rgb(packed), rgb)
    assert np.array_equal(unpack_rgb(np.array([0xFFFF8001, 0x00112233], dtype=np.uint32)), rgb[[0, 2]])


# --- errors ------------------------------------------------------------------------------------


def _xyz_rgb_records(n: int = 3) -> np.ndarray:
    dt = np.dtype(
        {"names": ["x", "y", "z", "rgb"], "formats": ["<f4"] * 4, "offsets": [0, 4, 8, 12], "itemsize": 16}
    )
    return np.zeros(n, dt)


XYZ = [("x", 0, F32), ("y", 4, F32), ("z", 8, F32)]


def test_missing_xyz_field_is_named() -> None:
    msg = _foreign_msg([("x", 0, F32), ("y", 4, F32), ("rgb", 12, F32)], _xyz_rgb_records())
    with pytest.raises(CloudFormatError, match=r"no 'z' field"):
        msg_to_cloud(msg)


def test_missing_rgb_only_fails_when_required() -> None:
    msg = _foreign_msg(XYZ, _xyz_rgb_records())
    assert msg_to_cloud(msg).rgb is None
    with pytest.raises(CloudFormatError, match=r"no 'rgb' or 'rgba' field"):
        msg_to_cloud(msg, require_rgb=True)


def test_missing_requested_extra_field_is_named() -> None:
    msg = _foreign_msg(XYZ, _xyz_rgb_records())
    with pytest.raises(CloudFormatError, match=r"no requested field 'affordance'"):
        msg_to_cloud(msg, fields=("affordance",))


def test_data_length_mismatch() -> None:
    msg = _foreign_msg(XYZ, _xyz_rgb_records(3))
    msg.data = bytes(40)  # 3 points of 16 bytes would need 48
    with pytest.raises(CloudFormatError, match=r"data length 40 != height\*row_step = 1\*48"):
        msg_to_cloud(msg)


def test_row_step_smaller_than_a_row() -> None:
    msg = _foreign_msg(XYZ, _xyz_rgb_records(3))
    msg.row_step, msg.height = 24, 2  # 2*24 == 48 bytes, but a row of 3 points needs 48
    with pytest.raises(CloudFormatError, match=r"row_step 24 < width\*point_step"):
        msg_to_cloud(msg)


def test_unsupported_datatype_is_named() -> None:
    msg = _foreign_msg([("x", 0, F32), ("y", 4, F32), ("z", 8, 42)], _xyz_rgb_records())
    with pytest.raises(CloudFormatError, match=r"field 'z' has unsupported datatype 42"):
        msg_to_cloud(msg)


def test_point_step_too_small_for_field_offset() -> None:
    msg = _foreign_msg([("x", 0, F32), ("y", 4, F32), ("z", 12, F64)], _xyz_rgb_records())
    with pytest.raises(
        CloudFormatError, match=r"point_step 16 too small for field 'z' \(FLOAT64 at offset 12\)"
    ):
        msg_to_cloud(msg)


def test_overlapping_fields_are_named() -> None:
    """x declared FLOAT64 at offset 0 covers y's bytes: refused, not decoded into coordinates."""
    msg = _foreign_msg([("x", 0, F64), ("y", 4, F32), ("z", 8, F32)], _xyz_rgb_records())
    with pytest.raises(CloudFormatError, match=r"fields 'x' and 'y' overlap \(bytes 4..7"):
        msg_to_cloud(msg)


def test_rgb_with_wrong_datatype_is_rejected() -> None:
    msg = _foreign_msg([*XYZ, ("rgb", 12, U8)], _xyz_rgb_records())
    with pytest.raises(CloudFormatError, match=r"field 'rgb' has datatype UINT8"):
        msg_to_cloud(msg)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"xyz": np.zeros((4, 2))}, r"xyz must have shape \(N, 3\), got \(4, 2\)"),
        ({"xyz": np.zeros((4, 3)), "rgb": np.zeros((3, 3), np.uint8)}, r"rgb must have shape \(4, 3\)"),
        ({"xyz": np.zeros((2, 3)), "rgb": np.full((2, 3), 1.5)}, r"float rgb must be finite and in \[0, 1\]"),
        ({"xyz": np.zeros((2, 3)), "rgb": np.full((2, 3), 300)}, r"integer rgb must be in \[0, 255\]"),
        (
            {"xyz": np.zeros((2, 3)), "extra_fields": {"rgb": np.zeros(2)}},
            r"'rgb' clashes with a standard field",
        ),
        (
            {"xyz": np.zeros((2, 3)), "extra_fields": {"affordance": np.zeros(3)}},
            r"'affordance' must have shape",
        ),
    ],
)
def test_encoder_rejects_bad_input(kwargs: dict, message: str) -> None:
    with pytest.raises(CloudFormatError, match=message):
        cloud_to_msg(**kwargs)


# --- speed -------------------------------------------------------------------------------------


def test_10k_point_encode_plus_decode_is_fast() -> None:
    """Guards against the per-element data path (hundreds of ms); ~1 ms is typical, 20 ms is a bug."""
    xyz, rgb, affordance = _random_cloud(10_000, seed=7)
    extra = {"affordance": affordance}
    msg_to_cloud(cloud_to_msg(xyz, rgb, extra), fields=("affordance",))  # warm-up (lazy imports)
    times = []
    for _ in range(15):
        t0 = time.perf_counter()
        cloud = msg_to_cloud(cloud_to_msg(xyz, rgb, extra), fields=("affordance",), require_rgb=True)
        times.append(time.perf_counter() - t0)
    assert np.array_equal(cloud.xyz, xyz)
    assert sorted(times)[len(times) // 2] < 0.020
