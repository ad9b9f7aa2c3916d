#!/usr/bin/env python3
"""Benchmark of the PointCloud2 codec against a plain-numpy reference of the same layout.

The reference is what a careful hand-written codec for ONE known layout does (a structured dtype,
np.frombuffer, a per-field NaN mask as sensor_msgs_py's read_points(skip_nans=True), shifts for
the packed rgb word); pack_msgs_py's codec reads any layout and validates its inputs, so at or under
1.0x means the generality costs nothing. Both run interleaved in the same rounds and each figure is
the median over rounds of the per-round time ratio (this machine is shared; absolute times move).
Outputs are checked equal before timing.

Cases: 10k and 300k points in the canonical layout (x y z rgb affordance, float32, all finite),
and a RealSense-like organised 640 x 480 cloud with 30 % NaN points (realsense2_camera's layout:
x y z at 0 4 8, rgb at 16, point_step 20) decoded; its points are encoded in the canonical layout.

    .venv/bin/python scripts/bench_codec.py [--rounds 21]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
from bench_foundation import machine

from pack_msgs_py.pointcloud2 import FieldSpec, cloud_to_msg, decode_cloud, encode_cloud, msg_to_cloud

F32 = 7
CANONICAL = np.dtype({"names": ["x", "y", "z", "rgb", "affordance"], "formats": ["<f4"] * 5})
REALSENSE = np.dtype(
    {"names": ["x", "y", "z", "rgb"], "formats": ["<f4"] * 4, "offsets": [0, 4, 8, 16], "itemsize": 20}
)


# --- the reference: plain numpy for one known layout -------------------------------------------


def ref_encode(xyz: np.ndarray, rgb: np.ndarray, affordance: np.ndarray) -> bytes:
    arr = np.empty(len(xyz), CANONICAL)
    arr["x"], arr["y"], arr["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    c = rgb.astype(np.uint32)
    arr["rgb"] = ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).view(np.float32)
    arr["affordance"] = affordance
    return arr.tobytes()


def ref_decode(data: bytes, dtype: np.dtype, extra: tuple[str, ...]) -> tuple:
    arr = np.frombuffer(data, dtype=dtype)
    mask = np.isfinite(arr["x"]) & np.isfinite(arr["y"]) & np.isfinite(arr["z"])
    if not mask.all():
        arr = arr[mask]
    xyz = np.stack([arr["x"], arr["y"], arr["z"]], axis=-1)
    word = arr["rgb"].view(np.uint32)
    rgb = np.stack([(word >> 16) & 255, (word >> 8) & 255, word & 255], axis=-1).astype(np.uint8)
    return xyz, rgb, {name: arr[name].astype(np.float32) for name in extra}


def ref_cloud_to_msg(xyz: np.ndarray, rgb: np.ndarray, affordance: np.ndarray):
    """The reference bytes in a PointCloud2 the way sensor_msgs_py.create_cloud builds it, with the
    header cloud_to_msg writes (frame id, zero stamp)."""
    import array

    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import Header

    msg = PointCloud2()
    msg.header = Header(frame_id="box")
    msg.height, msg.width = 1, len(xyz)
    names = CANONICAL.names
    msg.fields = [PointField(name=n, offset=4 * i, datatype=F32, count=1) for i, n in enumerate(names)]
    msg.point_step, msg.row_step = 20, 20 * len(xyz)
    msg.is_bigendian, msg.is_dense = False, False
    msg.data = array.array("B", ref_encode(xyz, rgb, affordance))
    return msg


# --- cases -------------------------------------------------------------------------------------


def canonical_case(n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-0.3, 0.3, (n, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, (n, 3), dtype=np.uint8)
    aff = rng.random(n, dtype=np.float32)
    return {"xyz": xyz, "rgb": rgb, "aff": aff}


def realsense_case(seed: int) -> dict:
    """640 x 480 organised, 30 % of the points NaN (no depth), bytes in realsense2_camera's layout."""
    rng = np.random.default_rng(seed)
    h, w = 480, 640
    v, u = np.mgrid[0:h, 0:w]
    z = rng.uniform(0.3, 1.2, (h, w)).astype(np.float32)
    xyz = np.stack([(u - 320) * z / 615.0, (v - 240) * z / 615.0, z], -1).reshape(-1, 3).astype(np.float32)
    xyz[rng.random(h * w) < 0.3] = np.nan
    rgb = rng.integers(0, 256, (h * w, 3), dtype=np.uint8)
    rec = np.zeros(h * w, REALSENSE)
    rec["x"], rec["y"], rec["z"] = xyz.T
    c = rgb.astype(np.uint32)
    rec["rgb"] = ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).view(np.float32)
    return {"xyz": xyz, "rgb": rgb, "aff": rng.random(h * w, dtype=np.float32), "realsense": rec.tobytes()}


def realsense_msg(data: bytes):
    import array

    from sensor_msgs.msg import PointCloud2, PointField

    msg = PointCloud2()
    msg.height, msg.width = 480, 640
    msg.fields = [PointField(name=n, offset=o, datatype=F32, count=1) for n, o in zip("xyz", (0, 4, 8))]
    msg.fields.append(PointField(name="rgb", offset=16, datatype=F32, count=1))
    msg.point_step, msg.row_step = 20, 20 * 640
    msg.is_bigendian, msg.is_dense = False, False
    msg.data = array.array("B", data)
    return msg


# --- timing ------------------------------------------------------------------------------------


def check_same(ours: tuple, ref: tuple) -> None:
    xyz, rgb, extra = ref
    assert np.array_equal(ours.xyz, xyz) and np.array_equal(ours.rgb, rgb), "decoders disagree"
    assert all(np.array_equal(ours.fields[k], v) for k, v in extra.items()), "decoders disagree"


def once(fn: Callable[[], object], repeats: int) -> float:
    """Seconds per call over `repeats` back-to-back calls (one sample)."""
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t) / repeats


def compare(pairs: dict[str, tuple[Callable, Callable]], rounds: int) -> list[tuple]:
    """(name, ours ms, reference ms, median per-round ratio) for each pair, interleaved."""
    times = {name: ([], []) for name in pairs}
    repeats = {}
    for name, (ours, ref) in pairs.items():
        ours(), ref()
        repeats[name] = max(1, round(0.004 / once(ref, 3)))  # samples of about 4 ms each
    for r in range(rounds):
        for name, (ours, ref) in pairs.items():
            first, second = (ours, ref) if r % 2 else (ref, ours)  # alternate who goes first
            a = once(first, repeats[name])
            b = once(second, repeats[name])
            t_ours, t_ref = (a, b) if r % 2 else (b, a)
            times[name][0].append(t_ours)
            times[name][1].append(t_ref)
    med = statistics.median
    return [
        (name, 1000 * med(o), 1000 * med(f), med(x / y for x, y in zip(o, f)))
        for name, (o, f) in times.items()
    ]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=21)
    args = parser.parse_args()
    print(f"machine: {machine()}, numpy {np.__version__}")
    canonical_fields = [FieldSpec(n, 4 * i, F32) for i, n in enumerate(CANONICAL.names)]
    pairs: dict[str, tuple[Callable, Callable]] = {}
    for label, case in (("10k", canonical_case(10_000, 0)), ("300k", canonical_case(300_000, 1))):
        xyz, rgb, aff = case["xyz"], case["rgb"], case["aff"]
        data = ref_encode(xyz, rgb, aff)
        assert encode_cloud(xyz, rgb, {"affordance": aff})[2] == data, "encoders disagree"
        n = len(xyz)
        check_same(
            decode_cloud(canonical_fields, 20, 20 * n, 1, n, False, data, read_fields=("affordance",)),
            ref_decode(data, CANONICAL, ("affordance",)),
        )
        msg = cloud_to_msg(xyz, rgb, {"affordance": aff})
        pairs[f"encode, {label}"] = (
            lambda x=xyz, c=rgb, a=aff: cloud_to_msg(x, c, {"affordance": a}),
            lambda x=xyz, c=rgb, a=aff: ref_cloud_to_msg(x, c, a),
        )
        pairs[f"decode, {label}"] = (
            lambda m=msg: msg_to_cloud(m, fields=("affordance",), require_rgb=True),
            lambda m=msg: ref_decode(m.data, CANONICAL, ("affordance",)),
        )
    rs = realsense_case(2)
    msg = realsense_msg(rs["realsense"])
    check_same(msg_to_cloud(msg, require_rgb=True), ref_decode(msg.data, REALSENSE, ()))
    pairs["encode, realsense 640x480 (30 % NaN kept)"] = (
        lambda: cloud_to_msg(rs["xyz"], rs["rgb"], {"affordance": rs["aff"]}),
        lambda: ref_cloud_to_msg(rs["xyz"], rs["rgb"], rs["aff"]),
    )
    pairs["decode, realsense 640x480 (30 % NaN dropped)"] = (
        lambda: msg_to_cloud(msg, require_rgb=True),
        lambda: ref_decode(msg.data, REALSENSE, ()),
    )
    rows = compare(pairs, args.rounds)
    print(
        f"\n{args.rounds} interleaved rounds of ~4 ms samples; ratio: median of per-round ours / reference\n"
    )
    print("| PointCloud2 (message level) | pack_msgs_py ms | numpy reference ms | ratio |")
    print("|---|---|---|---|")
    for name, ours, ref, ratio in rows:
        print(f"| {name} | {ours:.3f} | {ref:.3f} | {ratio:.2f}x |")


if __name__ == "__main__":
    main()
