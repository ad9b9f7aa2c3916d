"""Conversions between the stamp forms the suite meets and builtin_interfaces/Time."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time

__all__ = ["StampLike", "time_msg_to_tuple", "to_time_msg"]

StampLike = Any
"""None (zero time), a Time message, an rclpy Time (has ``to_msg``), (sec, nanosec) or seconds."""


def to_time_msg(stamp: StampLike = None) -> Time:
    """Build a Time message from any accepted stamp form, so callers need not care which they hold."""
    from builtin_interfaces.msg import Time

    if stamp is None:
        return Time()
    if isinstance(stamp, Time):
        return Time(sec=stamp.sec, nanosec=stamp.nanosec)
    if hasattr(stamp, "to_msg"):
        return stamp.to_msg()
    if isinstance(stamp, (tuple, list)):
        if len(stamp) != 2:
            raise ValueError(f"stamp tuple must be (sec, nanosec), got {stamp!r}")
        sec, nanosec = int(stamp[0]), int(stamp[1])
        if not 0 <= nanosec < 1_000_000_000:
            raise ValueError(f"stamp nanosec must be in [0, 1e9), got {nanosec}")
        return Time(sec=sec, nanosec=nanosec)
    if isinstance(stamp, (int, float)) and not isinstance(stamp, bool):
        if not math.isfinite(stamp):
            raise ValueError(f"stamp seconds must be finite, got {stamp!r}")
        if isinstance(stamp, int):
            return Time(sec=stamp, nanosec=0)
        # whole seconds, then the rest in nanoseconds (not seconds * 1e9, which at ~1.8e18 ns keeps
        # only 256 ns steps): the Time gives the same float seconds back
        sec = math.floor(stamp)
        nanosec = round((stamp - sec) * 1e9)
        if nanosec >= 1_000_000_000:
            sec, nanosec = sec + 1, nanosec - 1_000_000_000
        return Time(sec=int(sec), nanosec=int(nanosec))
    raise TypeError(f"unsupported stamp type {type(stamp).__name__}")


def time_msg_to_tuple(stamp: Time) -> tuple[int, int]:
    """(sec, nanosec) of a Time message: hashable and comparable, unlike the message."""
    return int(stamp.sec), int(stamp.nanosec)
