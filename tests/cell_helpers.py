"""Helpers for the cell's DDS integration tests: nodes as real processes, a listening participant.

Every node runs as its own process (``python -m <module> --ros-args -p ...``) through the same
NodeProcess class pack_cell uses, on an isolated domain with discovery limited to localhost.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest
from dds_helpers import Participant
from rclpy.node import Node

from pack_cell.bringup import NodeProcess
from pack_msgs_py import (
    ITEM_CLOUD_TOPIC,
    ITEM_FRAME,
    PREDICTION_TOPIC,
    SCENE_CLOUD_TOPIC,
    cloud_to_msg,
    latched_qos,
)
from pack_msgs_py.typed_msgs import from_msg, message_type, to_msg

CELL_DOMAIN_ID = 20 + os.getpid() % 70  # 20..89: apart from test_msgs_dds's 100..200


def ros_value(value: Any) -> str:
    """A Python value as a ``-p name:=value`` right-hand side (YAML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(ros_value(v) for v in value) + "]"
    return str(value)


class Cell:
    """Starts node processes with logs in ``log_dir``; stops every one of them at the end."""

    def __init__(self, log_dir: Path, env: dict[str, str]) -> None:
        self.log_dir, self.env = log_dir, env
        self.nodes: list[NodeProcess] = []

    def start(self, module: str, name: str | None = None, **params: Any) -> NodeProcess:
        name = name or module.rsplit(".", 1)[-1]
        argv = [sys.executable, "-u", "-m", module, "--ros-args"]
        for key, value in params.items():
            argv += ["-p", f"{key}:={ros_value(value)}"]
        node = NodeProcess(name, argv, self.log_dir / f"{name}_{len(self.nodes)}.log", echo=False)
        node.start(self.env)
        self.nodes.append(node)
        return node

    def log(self, node: NodeProcess) -> str:
        return node.log_path.read_text() if node.log_path.exists() else ""

    def stop_all(self) -> None:
        for node in reversed(self.nodes):
            node.stop(grace_s=5.0)


@pytest.fixture
def cell_env(monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest) -> dict[str, str]:
    """Isolated domain for this test's processes and for the test's own participant (a test module
    may set DDS_DOMAIN_ID to keep apart from the others)."""
    domain = getattr(request.module, "DDS_DOMAIN_ID", CELL_DOMAIN_ID)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return dict(os.environ)


@pytest.fixture
def cell(tmp_path: Path, cell_env: dict[str, str]) -> Iterator[Cell]:
    c = Cell(tmp_path / "logs", cell_env)
    yield c
    c.stop_all()


class Listener(Participant):
    """A participant in the test process whose node collects what the cell publishes, calls its
    services and sends it orders, as an integrator's script would."""

    def __init__(self) -> None:
        super().__init__()
        self.main: Node = self.node("test_listener")

    def collect(self, msg_type: type, topic: str, qos: Any) -> list:
        received: list = []
        self.main.create_subscription(msg_type, topic, received.append, qos)
        return received

    def collect_payloads(self, cls: type, topic: str, qos: Any) -> list:
        """The payloads (``pack_msgs_py.payloads``) of the typed messages received on ``topic``."""
        received: list = []
        self.main.create_subscription(
            message_type(cls), topic, lambda msg: received.append(from_msg(msg, cls)), qos
        )
        return received

    def call(self, srv_type: type, name: str, request: Any, timeout_s: float = 60.0) -> Any:
        """Call a service of the cell and return its response (asserts it answers in time)."""
        client = self.main.create_client(srv_type, name)
        assert self.spin_until(client.service_is_ready, 60.0), f"no server for {name}"
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout_s), f"{name} did not answer within {timeout_s} s"
        return future.result()

    def order(self, items: Sequence[str], order_id: str = "", **options: Any) -> OrderCall:
        """Send a PackOrder goal; the returned call collects its feedback and result."""
        from pack_msgs_py.payloads import Order

        return OrderCall(self, Order(items=tuple(items), order_id=order_id, **options))

    def send_goal(self, goal: Any) -> OrderCall:
        """Send a PackOrder goal message as given (``PackOrder.Goal(items=[""], verify=3)``): what a
        script that builds the message itself may send, which the Order payload would refuse to
        build at the sender; the returned call collects its feedback and result."""
        return OrderCall(self, goal)


class OrderCall:
    """One PackOrder goal sent by a Listener: its feedback (PackedItem payloads) as it comes, and
    the OrderResult payload once the packer answers."""

    def __init__(self, listener: Listener, order: Any) -> None:
        from pack_interfaces.action import PackOrder
        from rclpy.action import ActionClient

        from pack_msgs_py import PACK_ORDER_ACTION

        self.listener = listener
        self.feedback: list = []
        self.progress: list[tuple[int, int]] = []
        self.client = ActionClient(listener.main, PackOrder, PACK_ORDER_ACTION)
        assert listener.spin_until(lambda: self.client.server_is_ready(), 120.0), "no PackOrder server"
        goal = order if isinstance(order, PackOrder.Goal) else to_msg(order)
        self._goal = self.client.send_goal_async(goal, feedback_callback=self._on_feedback)
        self._result: Any = None

    def _on_feedback(self, msg: Any) -> None:
        from pack_msgs_py.payloads import PackedItem

        self.feedback.append(from_msg(msg.feedback.item, PackedItem))
        self.progress.append((msg.feedback.done, msg.feedback.total))

    def accepted(self, timeout_s: float = 30.0) -> bool:
        assert self.listener.spin_until(self._goal.done, timeout_s), "the goal was not answered"
        return bool(self._goal.result().accepted)

    def cancel(self, timeout_s: float = 30.0) -> Any:
        assert self.accepted(), "the goal was rejected"
        future = self._goal.result().cancel_goal_async()
        assert self.listener.spin_until(future.done, timeout_s), "the cancel was not answered"
        return future.result()

    def result(self, timeout_s: float = 600.0) -> tuple[Any, int]:
        """(the OrderResult payload, the goal's final status)."""
        from pack_msgs_py.payloads import OrderResult

        if self._result is None:
            assert self.accepted(), "the goal was rejected"
            self._result = self._goal.result().get_result_async()
        assert self.listener.spin_until(self._result.done, timeout_s), "no result in time"
        answer = self._result.result()
        return from_msg(answer.result.result, OrderResult), answer.status


@pytest.fixture
def listener(cell_env: dict[str, str]) -> Iterator[Listener]:
    lis = Listener()
    yield lis
    lis.close()


def affordance_node_with_item(
    cell: Cell, listener: Listener, item: str = "lemon"
) -> tuple[NodeProcess, Any, list]:
    """An affordance node (``item_must_follow_scene`` off) that has been sent the item's cloud:
    (the node, a latched publisher of scene clouds, the list its predictions arrive in)."""
    from sensor_msgs.msg import PointCloud2

    from pack_msgs_py.payloads import AffordancePrediction
    from pack_sim.assets.item_cloud import item_cloud

    predictions = listener.collect_payloads(AffordancePrediction, PREDICTION_TOPIC, latched_qos())
    scene_pub = listener.main.create_publisher(PointCloud2, SCENE_CLOUD_TOPIC, latched_qos())
    item_pub = listener.main.create_publisher(PointCloud2, ITEM_CLOUD_TOPIC, latched_qos())
    node = cell.start("pack_affordance.affordance_node", item_must_follow_scene=False)
    assert listener.spin_until(lambda: "ready" in cell.log(node), 90.0), cell.log(node)
    assert listener.spin_until(lambda: scene_pub.get_subscription_count() > 0, 20.0)
    c = item_cloud(item, 2000)
    stamp = listener.main.get_clock().now()
    item_pub.publish(cloud_to_msg(c.xyz, c.rgb, frame_id=ITEM_FRAME, stamp=stamp))
    return node, scene_pub, predictions
