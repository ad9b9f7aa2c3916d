"""Real DDS: clouds and QoS profiles between two rclpy participants on an isolated domain.

Publisher and subscriber live in two private Contexts (two DDS participants), so samples go
through discovery, serialization and the transport rather than an in-process shortcut. The
fixtures live in this file on purpose: tests/conftest.py belongs to another package's tests.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from dds_helpers import Participant
from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.qos import QoSPolicyKind, QoSProfile
from sensor_msgs.msg import PointCloud2

from pack_msgs_py import (
    SCENE_CLOUD_TOPIC,
    cloud_subscription_qos,
    cloud_to_msg,
    latched_qos,
    msg_to_cloud,
    sensor_data_qos,
)

DEADLINE_S = 10.0
DOMAIN_ID = 100 + os.getpid() % 101  # 100..200, distinct for concurrent test processes


@pytest.fixture(scope="module", autouse=True)
def isolated_domain() -> Iterator[None]:
    """Set the domain and localhost-only discovery before any rclpy.init of this module."""
    keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture
def participants() -> Iterator[Callable[[], Participant]]:
    created: list[Participant] = []

    def make() -> Participant:
        created.append(Participant())
        return created[-1]

    yield make
    for p in reversed(created):
        p.close()


def _cloud(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(42)
    return (
        rng.uniform(-0.3, 0.3, size=(n, 3)).astype(np.float32),
        rng.integers(0, 256, size=(n, 3), dtype=np.uint8),
        rng.random(n, dtype=np.float32),
    )


def test_latched_10k_cloud_reaches_a_late_subscriber(participants: Callable[[], Participant]) -> None:
    xyz, rgb, affordance = _cloud(10_000)
    pub_side, sub_side = participants(), participants()
    pub_node = pub_side.node("cloud_publisher")
    publisher = pub_node.create_publisher(PointCloud2, SCENE_CLOUD_TOPIC, latched_qos())
    stamp = pub_node.get_clock().now()
    publisher.publish(cloud_to_msg(xyz, rgb, {"affordance": affordance}, stamp=stamp))

    # The subscriber only exists after the publish: transient local must replay the sample.
    received: list[PointCloud2] = []
    sub_node = sub_side.node("cloud_subscriber")
    sub_node.create_subscription(PointCloud2, SCENE_CLOUD_TOPIC, received.append, latched_qos())
    assert sub_side.spin_until(lambda: bool(received)), "latched cloud not received within 10 s"

    cloud = msg_to_cloud(received[0], fields=("affordance",), require_rgb=True)
    assert np.array_equal(cloud.xyz, xyz)
    assert np.array_equal(cloud.rgb, rgb)
    assert np.array_equal(cloud.fields["affordance"], affordance)
    assert cloud.frame_id == "box"
    assert cloud.stamp == (stamp.to_msg().sec, stamp.to_msg().nanosec)
    assert len(received) == 1  # depth 1: only the last sample is replayed


def test_best_effort_cloud_subscription_matches_a_latched_publisher(
    participants: Callable[[], Participant],
) -> None:
    """The default cloud subscription hears a latched (reliable) publisher, as a node relies on."""
    xyz, rgb, _ = _cloud(2_000)
    pub_side, sub_side = participants(), participants()
    publisher = pub_side.node("latched_pub").create_publisher(PointCloud2, "/pack/test/cloud", latched_qos())
    received: list[PointCloud2] = []
    sub_side.node("sensor_sub").create_subscription(
        PointCloud2, "/pack/test/cloud", received.append, cloud_subscription_qos("best_effort")
    )
    msg = cloud_to_msg(xyz, rgb)
    assert sub_side.spin_until(lambda: publisher.get_subscription_count() > 0), "no match within 10 s"
    # Volatile subscription: no replay, so publish (again) until one arrives.
    assert sub_side.spin_until(lambda: bool(received), each=lambda: publisher.publish(msg))
    cloud = msg_to_cloud(received[0], require_rgb=True)
    assert np.array_equal(cloud.xyz, xyz) and np.array_equal(cloud.rgb, rgb)


@pytest.mark.parametrize(
    ("pub_qos", "sub_qos", "policy"),
    [
        (sensor_data_qos(), cloud_subscription_qos("reliable"), QoSPolicyKind.RELIABILITY),
        (
            sensor_data_qos(),
            cloud_subscription_qos("best_effort", transient_local=True),
            QoSPolicyKind.DURABILITY,
        ),
    ],
    ids=["reliable-sub-vs-best-effort-pub", "transient-local-sub-vs-volatile-pub"],
)
def test_documented_incompatibilities_are_reported_by_dds(
    participants: Callable[[], Participant], pub_qos: QoSProfile, sub_qos: QoSProfile, policy: QoSPolicyKind
) -> None:
    """What qos.py's docstrings warn about really happens: DDS refuses to match."""
    pub_side, sub_side = participants(), participants()
    publisher = pub_side.node("pub").create_publisher(PointCloud2, "/pack/test/incompatible", pub_qos)
    events: list[QoSRequestedIncompatibleQoSInfo] = []
    sub_side.node("sub").create_subscription(
        PointCloud2,
        "/pack/test/incompatible",
        lambda _msg: None,
        sub_qos,
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=events.append),
    )
    assert sub_side.spin_until(lambda: bool(events)), "no incompatible-QoS event within 10 s"
    assert events[0].last_policy_kind == policy
    assert publisher.get_subscription_count() == 0
