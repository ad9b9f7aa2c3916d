"""affordance_node as a managed (lifecycle) node, driven over real DDS from a test participant.

The node runs as its own process with ``autostart: false`` and is brought up and down with the
lifecycle services (``~/get_state``, ``~/change_state``) and ``~/set_parameters``, on a domain of
its own (215..232, apart from cell_helpers' 20..89 and test_msgs_dds's 100..200, so this file can
run beside them).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from cell_helpers import Cell, Listener
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from pack_interfaces.msg import AffordancePrediction as AffordancePredictionMsg
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2

from pack_affordance.inference.defaults import TOP_K
from pack_msgs_py import (
    ITEM_CLOUD_TOPIC,
    ITEM_FRAME,
    PREDICTION_TOPIC,
    SCENE_CLOUD_TOPIC,
    AffordancePrediction,
    cloud_to_msg,
    latched_qos,
)
from pack_msgs_py.typed_msgs import from_msg

if TYPE_CHECKING:
    from cell_helpers import NodeProcess

pytestmark = pytest.mark.dds

DDS_DOMAIN_ID = 215 + os.getpid() % 18  # 215..232: distinct from the other DDS test files
NODE = "/affordance_node"
MODULE = "pack_affordance.affordance_node"
QUIET_S = 3.0  # how long "nothing is published" is watched
pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures, on DDS_DOMAIN_ID


class Lifecycle:
    """The node's lifecycle and parameter services, called from the test participant."""

    def __init__(self, listener: Listener, cell: Cell, node: NodeProcess) -> None:
        self.listener, self.cell, self.node = listener, cell, node
        main = listener.main
        self.get_state = main.create_client(GetState, f"{NODE}/get_state")
        self.change_state = main.create_client(ChangeState, f"{NODE}/change_state")
        self.set_parameters = main.create_client(SetParameters, f"{NODE}/set_parameters")

    def _call(self, client: Any, request: Any, timeout_s: float = 60.0) -> Any:
        ready = self.listener.spin_until(client.service_is_ready, timeout_s)
        assert ready, f"{client.srv_name} not available\n" + self.cell.log(self.node)
        future = client.call_async(request)
        assert self.listener.spin_until(future.done, timeout_s), self.cell.log(self.node)
        return future.result()

    def state(self) -> str:
        return self._call(self.get_state, GetState.Request()).current_state.label

    def transition(self, transition_id: int) -> bool:
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self._call(self.change_state, request).success

    def set(self, name: str, value: Any) -> tuple[bool, str]:
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        result = self._call(self.set_parameters, request).results[0]
        return result.successful, result.reason


def _scene(listener: Listener, frame: str = "box") -> PointCloud2:
    """A flat box floor, 4000 points with colours, stamped now."""
    rng = np.random.default_rng(0)
    n = 4000
    xyz = np.column_stack([rng.uniform(-0.19, 0.19, (n, 2)), np.zeros(n)]).astype(np.float32)
    rgb = rng.integers(0, 256, (n, 3), dtype=np.uint8)
    return cloud_to_msg(xyz, rgb, frame_id=frame, stamp=listener.main.get_clock().now())


def _item(listener: Listener) -> PointCloud2:
    """A coloured 3 cm sphere in the item frame, stamped now (so it follows the last scene)."""
    rng = np.random.default_rng(1)
    d = rng.normal(size=(2000, 3))
    xyz = (0.03 * d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    rgb = np.tile(np.array([[230, 210, 40]], np.uint8), (len(xyz), 1))
    return cloud_to_msg(xyz, rgb, frame_id=ITEM_FRAME, stamp=listener.main.get_clock().now())


def _stamp(msg: PointCloud2) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _quiet(listener: Listener) -> None:
    end = time.monotonic() + QUIET_S
    listener.spin_until(lambda: time.monotonic() > end, QUIET_S + 1.0)


def test_lifecycle_brings_the_node_up_and_down_over_dds(cell: Cell, listener: Listener) -> None:
    predictions: list[AffordancePredictionMsg] = []
    prediction_sub = listener.main.create_subscription(
        AffordancePredictionMsg, PREDICTION_TOPIC, predictions.append, latched_qos()
    )
    scene_pub = listener.main.create_publisher(PointCloud2, SCENE_CLOUD_TOPIC, latched_qos())
    item_pub = listener.main.create_publisher(PointCloud2, ITEM_CLOUD_TOPIC, latched_qos())
    node = cell.start(MODULE, autostart=False)
    lc = Lifecycle(listener, cell, node)
    log = lambda: cell.log(node)  # noqa: E731

    assert lc.state() == "unconfigured"
    ok, reason = lc.set("checkpoint", "baseline")  # read at configure only: refused, not ignored
    assert not ok and "read-only" in reason and "checkpoint" in reason
    ok, reason = lc.set("k", 0)  # a live setting is validated
    assert not ok and "k must be >= 1" in reason
    ok, reason = lc.set("box_turns", 3)  # the box has no third turns
    assert not ok and "box_turns must be one of (1, 2, 4)" in reason

    assert lc.transition(Transition.TRANSITION_CONFIGURE), log()
    assert lc.state() == "inactive"
    # Inactive: the publishers exist, but nothing listens and nothing is published.
    assert listener.spin_until(lambda: prediction_sub.get_publisher_count() > 0, 20.0), log()
    scene = _scene(listener)
    scene_pub.publish(scene)
    item_pub.publish(_item(listener))
    _quiet(listener)
    assert not predictions and scene_pub.get_subscription_count() == 0, log()

    assert lc.transition(Transition.TRANSITION_ACTIVATE), log()
    assert lc.state() == "active"
    assert listener.spin_until(lambda: bool(predictions), 60.0), log()  # the latched pair
    first = from_msg(predictions[-1], AffordancePrediction)
    assert abs(first.scene_stamp - _stamp(scene)) < 1e-6 and len(first.candidates) == TOP_K

    # Two skipped pairs of different severities (an older item: info; a wrong frame: warning)
    # once killed the worker; it must survive them and score the next good pair.
    scene_pub.publish(_scene(listener))
    assert listener.spin_until(lambda: "waiting for the next item" in log(), 20.0), log()
    scene_pub.publish(_scene(listener, frame="camera_link"))
    assert listener.spin_until(lambda: "expected 'box'" in log(), 20.0), log()
    assert lc.set("k", 2) == (True, "")  # applied live, to the next pair
    assert lc.set("box_turns", 2) == (True, "")  # the symmetry average, live too
    scene = _scene(listener)
    scene_pub.publish(scene)
    item_pub.publish(_item(listener))
    assert listener.spin_until(lambda: len(predictions) >= 2, 60.0), log()
    second = from_msg(predictions[-1], AffordancePrediction)
    assert abs(second.scene_stamp - _stamp(scene)) < 1e-6 and len(second.candidates) == 2

    assert lc.transition(Transition.TRANSITION_DEACTIVATE), log()
    assert lc.state() == "inactive"
    assert listener.spin_until(lambda: scene_pub.get_subscription_count() == 0, 20.0), log()
    count = len(predictions)
    scene_pub.publish(_scene(listener))
    item_pub.publish(_item(listener))
    _quiet(listener)
    assert len(predictions) == count, log()

    assert node.proc is not None and node.proc.poll() is None
    assert node.stop() == 0, log()
    assert "Traceback" not in log() and "Logger severity" not in log() and "worker: unexpected" not in log()


def test_failed_configure_is_logged_and_leaves_the_node_unconfigured(cell: Cell, listener: Listener) -> None:
    missing = "/nonexistent/affordance.pt"
    node = cell.start(MODULE, autostart=False, checkpoint=missing)
    lc = Lifecycle(listener, cell, node)
    assert not lc.transition(Transition.TRANSITION_CONFIGURE)
    assert lc.state() == "unconfigured"
    line = f"configure failed: checkpoint {missing} does not exist"
    assert listener.spin_until(lambda: line in cell.log(node), 10.0), cell.log(node)
    assert node.proc is not None and node.proc.poll() is None  # still serving lifecycle requests
    assert lc.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert lc.state() == "finalized"
    assert node.stop() == 0 and "Traceback" not in cell.log(node), cell.log(node)[-4000:]


def test_autostart_failure_exits_with_one_line_and_status_1(cell_env: dict[str, str]) -> None:
    missing = "/nonexistent/affordance.pt"
    res = subprocess.run(
        [sys.executable, "-m", MODULE, "--ros-args", "-p", f"checkpoint:={missing}"],
        env=cell_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    out = res.stdout + res.stderr
    assert res.returncode == 1, out
    assert [line for line in out.splitlines() if missing in line] == [
        f"[FATAL] checkpoint {missing} does not exist"
    ], out
    assert "Traceback" not in out


def test_a_stream_of_skipped_pairs_is_logged_once_per_period(cell: Cell, listener: Listener) -> None:
    """A camera at 30 Hz with no new item: every scene makes a pair that waits for the next item.
    The log says so once per SKIP_LOG_PERIOD_S, not 30 times a second (it was 270 KB a minute)."""
    from pack_affordance.affordance_node import SKIP_LOG_PERIOD_S, WAITING_SUFFIX

    scene_pub = listener.main.create_publisher(PointCloud2, SCENE_CLOUD_TOPIC, latched_qos())
    item_pub = listener.main.create_publisher(PointCloud2, ITEM_CLOUD_TOPIC, latched_qos())
    node = cell.start(MODULE)
    assert listener.spin_until(lambda: "active" in cell.log(node), 120.0), cell.log(node)
    item_pub.publish(_item(listener))  # older than every scene below
    seconds, sent = 3.0, 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        scene_pub.publish(_scene(listener))
        sent += 1
        listener.spin_until(lambda: False, 1 / 30)
    _quiet(listener)
    lines = [ln for ln in cell.log(node).splitlines() if "pair skipped" in ln and WAITING_SUFFIX in ln]
    assert sent > 30 and 1 <= len(lines) <= 1 + seconds / SKIP_LOG_PERIOD_S, (sent, lines)
