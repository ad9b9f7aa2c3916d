"""Topic/frame names are valid ROS names, and the QoS profiles say what their docstrings promise."""

from __future__ import annotations

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name

from pack_msgs_py import (
    cloud_input_profiles,
    cloud_subscription_qos,
    command_qos,
    latched_qos,
    names,
    reliability_from_string,
    sensor_data_qos,
)

TOPICS = [getattr(names, n) for n in names.__all__ if n.endswith("_TOPIC")]
SERVICES = [getattr(names, n) for n in names.__all__ if n.endswith(("_SERVICE", "_ACTION"))]
FRAMES = [getattr(names, n) for n in names.__all__ if n.endswith("_FRAME")]


def test_topic_names_are_valid_unique_and_relative() -> None:
    """The cell's own topics resolve in the node's namespace (two cells on one domain stay apart);
    only the camera driver's topic, which lives outside the cell, is absolute."""
    assert len(TOPICS) == 12 and len(set(TOPICS)) == len(TOPICS)
    for topic in TOPICS:
        assert validate_full_topic_name("/" + topic.lstrip("/")) is True
    assert [t for t in TOPICS if t.startswith("/")] == [names.REALSENSE_CLOUD_TOPIC]


def test_service_and_action_names_are_valid_relative_and_apart_from_the_topics() -> None:
    assert len(SERVICES) == 4 and not set(SERVICES) & set(TOPICS)
    for name in SERVICES:
        assert not name.startswith("/") and validate_full_topic_name("/" + name) is True


def test_frame_names_have_no_leading_slash() -> None:
    """tf2 rejects frame ids that start with '/'."""
    assert names.BOX_FRAME == "box" and len(FRAMES) == 4
    assert all(frame and not frame.startswith("/") for frame in FRAMES)


def test_sensor_data_qos() -> None:
    qos = sensor_data_qos()
    assert qos.reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos.durability == DurabilityPolicy.VOLATILE
    assert qos.history == HistoryPolicy.KEEP_LAST and qos.depth == 5
    assert sensor_data_qos(depth=2).depth == 2
    with pytest.raises(ValueError, match="depth must be >= 1"):
        sensor_data_qos(0)


def test_latched_qos() -> None:
    qos = latched_qos()
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.history == HistoryPolicy.KEEP_LAST and qos.depth == 1


@pytest.mark.parametrize(
    ("text", "policy"),
    [
        ("reliable", ReliabilityPolicy.RELIABLE),
        ("best_effort", ReliabilityPolicy.BEST_EFFORT),
        (" Best_Effort ", ReliabilityPolicy.BEST_EFFORT),
    ],
)
def test_reliability_from_string(text: str, policy: ReliabilityPolicy) -> None:
    assert reliability_from_string(text) == policy


@pytest.mark.parametrize("text", ["best-effort", "", "system_default", "1"])
def test_reliability_from_string_rejects_others(text: str) -> None:
    with pytest.raises(ValueError, match=r"reliability must be 'reliable' or 'best_effort', got"):
        reliability_from_string(text)


def test_cloud_subscription_qos() -> None:
    qos = cloud_subscription_qos("reliable")
    assert qos.reliability == ReliabilityPolicy.RELIABLE and qos.durability == DurabilityPolicy.VOLATILE
    assert qos.depth == 5 and qos.history == HistoryPolicy.KEEP_LAST
    assert cloud_subscription_qos().reliability == ReliabilityPolicy.BEST_EFFORT
    assert (
        cloud_subscription_qos("best_effort", transient_local=True).durability
        == DurabilityPolicy.TRANSIENT_LOCAL
    )
    with pytest.raises(ValueError, match="reliability must be"):
        cloud_subscription_qos("fast")


def _shape(qos: QoSProfile) -> tuple:
    return qos.reliability, qos.durability, qos.history, qos.depth


LATCHED = (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, HistoryPolicy.KEEP_LAST, 1)
SENSOR = (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, HistoryPolicy.KEEP_LAST, 2)
RELIABLE = (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, HistoryPolicy.KEEP_LAST, 2)


@pytest.mark.parametrize(
    ("choice", "shapes"),
    [
        ("auto", [LATCHED, SENSOR]),  # a latched publisher's last cloud and a camera driver alike
        ("latched", [LATCHED]),
        ("sensor", [SENSOR]),
        ("reliable", [RELIABLE]),
    ],
)
def test_cloud_input_profiles(choice: str, shapes: list[tuple]) -> None:
    assert [_shape(q) for q in cloud_input_profiles(choice)] == shapes


@pytest.mark.parametrize("choice", ["", "Latched", "best_effort", "fast"])
def test_cloud_input_profiles_reject_other_choices(choice: str) -> None:
    with pytest.raises(
        ValueError, match=r"cloud QoS must be one of \('auto', 'latched', 'sensor', 'reliable'\)"
    ):
        cloud_input_profiles(choice)


def test_command_qos() -> None:
    """Every command arrives, a burst is queued whole (keep all), a late subscriber gets no stale
    command."""
    shape = _shape(command_qos())
    assert shape[:3] == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, HistoryPolicy.KEEP_ALL)
