"""The cell's request and result payloads, and declaring node parameters from a table."""

from __future__ import annotations

import json

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from pack_msgs_py import (
    AffordancePrediction,
    ItemRequest,
    PayloadError,
    PlacementCandidate,
    PlacementCommand,
    PlacementResult,
    ResetRequest,
    parse_payload,
)
from pack_msgs_py.node_support import Param, declare_parameters, stamp_seconds


def test_reset_request_tells_a_sampled_scene_from_an_empty_box() -> None:
    assert ResetRequest().items == ()
    sampled = parse_payload('{"type": "reset_request", "version": 1, "seed": 4, "items": null}')
    assert isinstance(sampled, ResetRequest) and sampled.items is None and sampled.seed == 4
    with pytest.raises(PayloadError, match=r"reset_request.items\[1\]: expected a non-empty string"):
        ResetRequest(items=("apple", ""))


def test_older_placement_messages_still_parse_with_the_new_defaults() -> None:
    cmd = PlacementCommand.from_json(
        '{"type": "placement_command", "version": 1, "item": "apple", "x": 0, "y": 0}'
    )
    assert cmd.keep_if_unstable is True
    fields = json.loads(
        PlacementResult(
            request_id="r", item="apple", x=0, y=0, yaw=0, stable=True, at_rest=True, inside_box=True,
            start_penetration=False, final_position=(0, 0, 0), final_quaternion_wxyz=(1, 0, 0, 0), drift_xy=0,
            rotation_change_deg=0, support="floor",
        ).to_json()
    )  # fmt: skip
    for key in ("kept", "physics_s", "render_s"):
        fields.pop(key)
    assert PlacementResult.from_dict(fields).kept is True


def test_prediction_needs_a_candidate_and_round_trips() -> None:
    c = PlacementCandidate(x=0.1, y=-0.05, z=0.0, yaw=1.5708, score=0.93)
    p = AffordancePrediction(
        scene_stamp=1.5,
        item_stamp=2.0,
        frame_id="box",
        candidates=(c,),
        scene_points=10,
        item_points=5,
        checkpoint="developed",
        seconds=0.4,
    )
    assert parse_payload(p.to_json()) == p
    with pytest.raises(PayloadError, match="candidates: expected at least 1"):
        AffordancePrediction.from_dict({**json.loads(p.to_json()), "candidates": []})
    with pytest.raises(PayloadError, match="item_request.item: missing field"):
        ItemRequest.from_json('{"type": "item_request", "version": 1}')


def test_parameters_declared_from_a_table_take_overrides_and_typed_empty_lists() -> None:
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(
            "param_test",
            context=context,
            parameter_overrides=[Parameter("items", Parameter.Type.STRING_ARRAY, ["apple", "lemon"])],
        )
        values = declare_parameters(
            node,
            [
                Param("items", [], "items", str),
                Param("other", [], "other items", str),
                Param("rate", 2.0, "rate"),
                Param("yaws", [0.0, 90.0], "yaws"),
            ],
        )
        assert values == {"items": ["apple", "lemon"], "other": [], "rate": 2.0, "yaws": [0.0, 90.0]}
        assert node.describe_parameter("rate").description == "rate"
        with pytest.raises(ValueError, match="array_of"):
            declare_parameters(node, [Param("untyped", [], "no element type")])
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_stamp_seconds() -> None:
    from builtin_interfaces.msg import Time

    assert stamp_seconds(Time(sec=3, nanosec=500_000_000)) == 3.5
