"""QoS profiles of the packing cell, so publishers and subscribers agree by construction.

Matching rules that drive these choices (a publisher *offers*, a subscription *requests*):

* reliability: a RELIABLE publisher matches both RELIABLE and BEST_EFFORT subscriptions;
  a BEST_EFFORT publisher matches only BEST_EFFORT subscriptions.
* durability: a TRANSIENT_LOCAL publisher matches both TRANSIENT_LOCAL and VOLATILE
  subscriptions, but only a TRANSIENT_LOCAL subscription receives the stored last sample;
  a VOLATILE publisher does not match a TRANSIENT_LOCAL subscription at all.

rclpy is imported inside the functions so that ``import pack_msgs_py`` works without ROS.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile, ReliabilityPolicy

__all__ = [
    "CLOUD_INPUT_CHOICES",
    "cloud_input_profiles",
    "cloud_subscription_qos",
    "command_qos",
    "latched_qos",
    "reliability_from_string",
    "sensor_data_qos",
]

SENSOR_DATA_DEPTH = 5
"""History depth of the sensor-data profile (rclpy's qos_profile_sensor_data uses 5 too)."""

CLOUD_INPUT_DEPTH = 2
"""History depth of a cloud input: a node scores only the newest cloud, so two is plenty."""

CLOUD_INPUT_CHOICES = ("auto", "latched", "sensor", "reliable")
"""Values of a node's cloud-input QoS parameter (``scene_qos``, ``item_qos``)."""

COMMAND_DEPTH = 10
"""Depth given with command_qos's keep-all history (unused by keep all; kept for tools that show it)."""


def sensor_data_qos(depth: int = SENSOR_DATA_DEPTH) -> QoSProfile:
    """Best effort, volatile, keep last ``depth``: for streams where only the newest sample matters.

    As a subscription it matches every publisher (reliable or not, latched or not), which is why
    camera clouds are subscribed with it. As a publisher it only reaches best-effort subscribers.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def latched_qos() -> QoSProfile:
    """Reliable, transient local, keep last 1: the last sample is kept for late subscribers.

    Use it to publish data that changes rarely (the scene and item clouds, the best placement)
    and to subscribe when the node must get that last sample even if it starts later.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def reliability_from_string(value: str) -> ReliabilityPolicy:
    """Parse a ``reliability`` node parameter ("reliable" or "best_effort", any case).

    Raises ValueError on anything else, so a typo in a YAML file fails at start-up instead of
    quietly falling back to a profile that never matches.
    """
    from rclpy.qos import ReliabilityPolicy

    key = str(value).strip().lower()
    if key == "reliable":
        return ReliabilityPolicy.RELIABLE
    if key == "best_effort":
        return ReliabilityPolicy.BEST_EFFORT
    raise ValueError(f"reliability must be 'reliable' or 'best_effort', got {value!r}")


def cloud_subscription_qos(
    reliability: str = "best_effort", *, depth: int = SENSOR_DATA_DEPTH, transient_local: bool = False
) -> QoSProfile:
    """Profile for subscribing to point clouds: the sensor-data shape with a chosen reliability.

    "best_effort" (default) matches a realsense2_camera driver (reliable or best effort) and a
    latched publisher alike; "reliable" matches only reliable publishers but never drops a cloud.
    ``transient_local=True`` additionally fetches a latched publisher's last cloud on start-up,
    at the price of not matching volatile publishers (the camera driver) any more.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile

    policy = reliability_from_string(reliability)
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=policy,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE,
    )


def command_qos() -> QoSProfile:
    """Reliable, volatile, keep all: for the sim's services and the packer's action (a burst of
    requests queues; rclpy's default service QoS, keep last 10, drops the rest unanswered) and for
    result topics every one of which counts (packed items, placement results).

    Every request and result must arrive (reliable, and keep all: a burst of commands is
    queued, never overwritten as a keep-last queue would), but a node that starts later must not
    act on an old one (volatile: no replay).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        depth=COMMAND_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def cloud_input_profiles(choice: str) -> list[QoSProfile]:
    """The profiles one cloud input subscribes with, for a node's ``*_qos`` parameter value.

    * ``auto``: two subscriptions, latched (to receive a latched publisher's last cloud on
      start-up; it would not match a volatile camera driver) and sensor (best effort + volatile,
      to match a camera driver). A cloud may then arrive on both: the subscriber deduplicates.
    * ``latched``: only the latched one (a simulator or a replayed, latched topic).
    * ``sensor``: only the sensor one (a camera driver; no last cloud on start-up).
    * ``reliable``: reliable + volatile, depth 2 (no drops, reliable publishers only).

    Raises ValueError on any other choice, so a typo fails at configure time instead of
    subscribing with a profile that never matches.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if choice not in CLOUD_INPUT_CHOICES:
        raise ValueError(f"cloud QoS must be one of {CLOUD_INPUT_CHOICES}, got {choice!r}")
    latched = latched_qos()
    sensor = sensor_data_qos(depth=CLOUD_INPUT_DEPTH)
    reliable = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=CLOUD_INPUT_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    table = {"auto": [latched, sensor], "latched": [latched], "sensor": [sensor], "reliable": [reliable]}
    return table[choice]
