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


def test_every_request_to_the_simulator_is_answered(cell: Cell, listener: Listener) -> None:
    """Every command gets an answer naming what was wrong, and the box stays as it was: a present
    of an unknown item, a placement with a non-finite coordinate or an unknown item, a reset with
    an unknown item or mode; good ones are served (issue 35: the typed services)."""
    import math

    from pack_interfaces.srv import Place, Present, Reset

    from pack_msgs_py import PLACE_SERVICE, PRESENT_SERVICE, RESET_SERVICE, SCENE_STATE_TOPIC, latched_qos
    from pack_msgs_py.payloads import SceneState

    states = listener.collect_payloads(SceneState, SCENE_STATE_TOPIC, latched_qos())
    node = cell.start("pack_sim.sim_node")
    assert listener.spin_until(lambda: "ready in" in cell.log(node), 180.0), cell.log(node)

    refused = listener.call(Present, PRESENT_SERVICE, Present.Request(item="durian", request_id="p1"))
    assert (
        not refused.accepted and refused.error.startswith("present rejected:") and "durian" in refused.error
    )
    served = listener.call(Present, PRESENT_SERVICE, Present.Request(item="apple", request_id="p2"))
    assert served.accepted and served.item_points > 0 and served.item_stamp.sec > 0, served.error

    bad = listener.call(Place, PLACE_SERVICE, Place.Request(item="apple", x=math.nan, request_id="c1"))
    assert (
        bad.result.request_id == "c1" and "placement_command.x: expected a finite number" in bad.result.error
    )
    assert not bad.result.kept
    unknown = listener.call(Place, PLACE_SERVICE, Place.Request(item="durian", request_id="c2"))
    assert "durian" in unknown.result.error and not unknown.result.kept
    placed = listener.call(Place, PLACE_SERVICE, Place.Request(item="apple", x=0.05, y=0.02, request_id="c3"))
    assert placed.result.error == "" and placed.result.kept and placed.result.inside_box

    no_item = listener.call(Reset, RESET_SERVICE, Reset.Request(items=["durian"], request_id="r1"))
    assert no_item.state.request_id == "r1" and "durian" in no_item.state.error
    assert [i.name for i in no_item.state.items] == ["apple"]  # unchanged
    no_mode = listener.call(Reset, RESET_SERVICE, Reset.Request(mode="stability", request_id="r2"))
    assert "reset_request.mode" in no_mode.state.error
    emptied = listener.call(Reset, RESET_SERVICE, Reset.Request(request_id="r3"))
    assert emptied.state.error == "" and list(emptied.state.items) == []
    assert listener.spin_until(lambda: any(s.request_id == "r3" for s in states), 30.0)
    assert "still serving" not in cell.log(node), cell.log(node)[-2000:]
