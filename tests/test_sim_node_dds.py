"""sim_node over DDS from another process: each parameter is applied or refused, never accepted and
ignored, a bad value refused by name at start-up and on set (issue 37, finding 7); a present it
cannot serve is answered, not dropped."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

from pack_sim.scene_generation import SCENE_MODES
from pack_sim.sim_node import PARAMETERS

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

pytestmark = pytest.mark.dds
DDS_DOMAIN_ID = 201 + os.getpid() % 14  # 201..214 (Fast DDS refuses domains over 232)
pytest_plugins = ("cell_helpers",)


def test_every_sim_node_parameter_is_read_at_start_up_and_so_read_only() -> None:
    """The node reads them once, to build its simulator: a later set would be ignored."""
    assert all(p.read_only for p in PARAMETERS), [p.name for p in PARAMETERS if not p.read_only]
    limits = {p.name: p.limits for p in PARAMETERS}
    assert limits["scene_points"][0] >= 1 and limits["item_points"][0] >= 1 and limits["camera_z"][0] > 0
    scene_mode = next(p for p in PARAMETERS if p.name == "scene_mode")
    assert all(mode in scene_mode.description for mode in SCENE_MODES)


def _set(listener: Listener, cell: Cell, node: Any, name: str, value: Any) -> tuple[bool, str]:
    client = listener.main.create_client(SetParameters, "/sim_node/set_parameters")
    # the parameter services exist from the node's first line; it answers once it spins (ready)
    assert listener.spin_until(lambda: "ready in" in cell.log(node), 180.0), cell.log(node)
    assert listener.spin_until(client.service_is_ready, 30.0), cell.log(node)
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    future = client.call_async(request)
    assert listener.spin_until(future.done, 30.0), cell.log(node)
    result = future.result().results[0]
    return result.successful, result.reason


def test_a_set_is_refused_and_bad_start_up_values_are_named(cell: Cell, listener: Listener) -> None:
    node = cell.start("pack_sim.sim_node")
    for name, value in (("seed", 5), ("scene_points", 500), ("item_points", -5), ("camera_z", -1.0)):
        ok, reason = _set(listener, cell, node, name, value)
        assert not ok and reason, (name, reason)
    node.stop()
    for name, value, words in (
        ("scene_points", -5, "scene_points"),
        ("item_points", 0, "item_points"),
        ("scene_mode", "stability", "scene_mode must be one of semantic, random, order"),
    ):
        bad = cell.start("pack_sim.sim_node", name=f"sim_bad_{name}", **{name: value})
        assert bad.proc is not None and bad.proc.wait(timeout=120) != 0, cell.log(bad)
        assert words in cell.log(bad), cell.log(bad)[-2000:]


def test_a_present_of_an_unknown_item_is_answered(cell: Cell, listener: Listener) -> None:
    """Every command gets an answer: a refused present comes back on the scene state topic with its
    request_id and the reason (the box unchanged), as a refused reset does."""
    from std_msgs.msg import String

    from pack_msgs_py import (
        PRESENT_TOPIC,
        SCENE_STATE_TOPIC,
        ItemRequest,
        SceneState,
        command_qos,
        from_string_msg,
        latched_qos,
        to_string_msg,
    )

    states = listener.collect(String, SCENE_STATE_TOPIC, latched_qos())
    node = cell.start("pack_sim.sim_node")
    assert listener.spin_until(lambda: "ready in" in cell.log(node), 180.0), cell.log(node)
    pub = listener.main.create_publisher(String, PRESENT_TOPIC, command_qos())
    assert listener.spin_until(lambda: pub.get_subscription_count() > 0, 30.0)
    pub.publish(to_string_msg(ItemRequest(item="durian", request_id="p1")))

    def answer() -> SceneState | None:
        found = [from_string_msg(m, SceneState) for m in states]
        return next((s for s in found if s.request_id == "p1"), None)

    assert listener.spin_until(lambda: answer() is not None, 60.0), cell.log(node)
    a = answer()
    assert a is not None and a.error.startswith("present rejected:") and "durian" in a.error, a.error
    assert a.items == ()  # the box as it was: empty
