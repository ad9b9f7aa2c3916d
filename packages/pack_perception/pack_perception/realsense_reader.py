"""Which reader plays a RealSense recording: the RealSense SDK where it is installed, else the
pure-Python reader of this package. Its own module so the two readers never import each other.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from pack_perception import realsense_sdk
from pack_perception.bags import BagError
from pack_perception.realsense_bag import RealSenseFrame, read_realsense_bag

READERS = ("auto", "sdk", "python")
"""``sdk``: pyrealsense2; ``python``: realsense_bag's reader; ``auto``: the SDK where installed."""


def read_recording(path: str | Path, reader: str = "auto") -> Iterator[RealSenseFrame]:
    """A RealSense recording's frames: with the RealSense SDK (``sdk``), the pure-Python reader
    (``python``), or the SDK where pyrealsense2 is installed and the pure-Python reader elsewhere."""
    if reader not in READERS:
        raise BagError(f"reader must be one of {READERS}, got {reader!r}")
    if reader == "sdk" or (reader == "auto" and realsense_sdk.sdk_version() is not None):
        return realsense_sdk.read_sdk_recording(path)
    return read_realsense_bag(path)
