"""Micro-benchmark of the PointCloud2 codec, called by the project benchmark script.

Reports medians so one scheduler hiccup on a 2-core CI machine does not decide the figure.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from .pointcloud2 import cloud_to_msg, msg_to_cloud


def _median_ms(fn: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def benchmark_codec(n: int = 10000, repeats: int = 50) -> dict[str, Any]:
    """Median milliseconds of encode/decode of an n-point xyz+rgb+affordance cloud.

    encode_ms: cloud_to_msg; decode_ms: msg_to_cloud; serialize_ms / deserialize_ms: rclpy's
    CDR (de)serialisation of that message, i.e. what a publish/receive adds on top.
    The round trip is checked once for exactness so a fast but wrong codec cannot report.
    """
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    if n < 1 or repeats < 1:
        raise ValueError("n and repeats must be >= 1")
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-0.3, 0.3, size=(n, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
    affordance = rng.random(n, dtype=np.float32)
    extra = {"affordance": affordance}

    msg = cloud_to_msg(xyz, rgb, extra)
    raw = serialize_message(msg)
    back = msg_to_cloud(deserialize_message(raw, PointCloud2), fields=("affordance",), require_rgb=True)
    if not (
        np.array_equal(back.xyz, xyz)
        and np.array_equal(back.rgb, rgb)
        and np.array_equal(back.fields["affordance"], affordance)
    ):
        raise RuntimeError("PointCloud2 codec round trip is not exact")

    for _ in range(3):  # warm caches and lazy imports
        msg_to_cloud(cloud_to_msg(xyz, rgb, extra), fields=("affordance",))
    return {
        "n": n,
        "repeats": repeats,
        "bytes": len(msg.data),
        "encode_ms": _median_ms(lambda: cloud_to_msg(xyz, rgb, extra), repeats),
        "decode_ms": _median_ms(lambda: msg_to_cloud(msg, fields=("affordance",), require_rgb=True), repeats),
        "serialize_ms": _median_ms(lambda: serialize_message(msg), repeats),
        "deserialize_ms": _median_ms(lambda: deserialize_message(raw, PointCloud2), repeats),
    }


if __name__ == "__main__":
    for key, value in benchmark_codec().items():
        print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
