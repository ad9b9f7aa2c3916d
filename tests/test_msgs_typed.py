"""Payloads <-> pack_interfaces messages: every payload survives the trip, through real CDR bytes,
and a bad field in a received message is refused naming it."""

from __future__ import annotations

import dataclasses
import math

import pytest
from pack_interfaces.action import PackOrder
from pack_interfaces.msg import PackedItem as PackedItemMsg
from pack_interfaces.srv import Place, Reset
from rclpy.serialization import deserialize_message, serialize_message

from pack_msgs_py.payloads import (
    AffordancePrediction,
    ItemRequest,
    Order,
    OrderResult,
    PackedItem,
    Payload,
    PayloadError,
    PlacementCandidate,
    PlacementCommand,
    PlacementResult,
    ResetRequest,
    SceneItemState,
    SceneState,
)
from pack_msgs_py.typed_msgs import from_msg, message_type, seconds_to_time, time_to_seconds, to_msg

ITEM = SceneItemState(
    name="apple",
    instance="apple_0",
    hard=False,
    stackable=False,
    position=(0.01, -0.02, 0.035),
    quaternion_wxyz=(0.92387953, 0.0, 0.0, 0.38268343),
    size=(0.07, 0.07, 0.07),
)
PACKED = PackedItem(
    order_id="o-1",
    index=2,
    item="milk",
    hard=True,
    placed=True,
    x=0.1,
    y=-0.05,
    z=0.0,
    yaw=1.5707963,
    score=0.87,
    attempts=1,
    stable=True,
    ms=0.12,
    md=None,
    ms_lt_md=None,
    plausible=True,
    clause="soft_near_soft",
    final_position=(0.101, -0.049, 0.1),
    present_s=0.2,
    predict_s=0.12,
    place_s=0.4,
    sense_s=0.05,
    total_s=0.9,
    checked=3,
    chosen_rank=2,
    rule_checked=1,
    chosen_from="rule",
    twin_accepted=True,
    twin_clause="soft_near_soft",
    verify_s=0.3,
    twin_build_s=0.1,
)
RESULT = PlacementResult(
    request_id="o-1/2",
    item="milk",
    x=0.1,
    y=-0.05,
    yaw=1.5,
    stable=False,
    at_rest=True,
    inside_box=True,
    start_penetration=False,
    final_position=(0.11, -0.04, 0.1),
    final_quaternion_wxyz=(0.7071068, 0.0, 0.7071068, 0.0),
    drift_xy=0.014,
    rotation_change_deg=90.0,
    support="sugar_box_0",
    kept=False,
    physics_s=0.3,
    outside="",
    supports=("sugar_box_0", "floor"),
    touching=("sugar_box_0", "floor", "apple_0"),
)

SAMPLES: list[Payload] = [
    ITEM,
    SceneState(items=(ITEM,), seed=7, stamp=1766527200.123456789, generation="ab12", request_id="r"),
    SceneState(items=(), seed=None, stamp=0.0, error="reset rejected: unknown item 'x'"),
    PlacementCandidate(x=0.1, y=0.2, z=0.03, yaw=-0.5, score=0.99),
    AffordancePrediction(
        scene_stamp=1766527200.5,
        item_stamp=1766527201.25,
        frame_id="box",
        candidates=(PlacementCandidate(x=0.1, y=0.2, z=0.03, yaw=-0.5, score=0.99),) * 2,
        scene_points=4096,
        item_points=1024,
        checkpoint="developed.pt",
        seconds=0.12,
    ),
    RESULT,
    dataclasses.replace(RESULT, error="unknown item 'x'", supports=(), touching=()),
    PACKED,
    dataclasses.replace(PACKED, ms=None, md=0.3, ms_lt_md=False, twin_accepted=None, chosen_from=""),
    OrderResult(order_id="o-1", items=(PACKED,) * 3, completed=True, report_dir="/tmp/r", seconds=4.5),
    OrderResult(order_id="o-2", items=(), completed=False, report_dir="", seconds=0.0, cancelled=True),
    ItemRequest(item="apple", request_id="o-1/0"),
    PlacementCommand(item="milk", x=0.1, y=-0.05, yaw=0.5, request_id="r1", keep_if_unstable=False),
    ResetRequest(seed=3, items=("apple", "milk"), mode="random", request_id="o-1/reset"),
    ResetRequest(seed=0, items=None),
    ResetRequest(),
    Order(items=("apple", "milk"), order_id="o-1"),
    Order(items=("apple",), order_id="", retries=0, verify=False),
]


@pytest.mark.parametrize("payload", SAMPLES, ids=lambda p: type(p).__name__)
def test_round_trip_through_cdr_bytes(payload: Payload) -> None:
    msg = to_msg(payload)
    assert isinstance(msg, message_type(type(payload)))
    wire = deserialize_message(serialize_message(msg), type(msg))
    assert from_msg(wire, type(payload)) == payload


def test_every_payload_has_a_message() -> None:
    from pack_msgs_py.payloads import payload_types

    covered = {type(p) for p in SAMPLES}
    suite = {cls for cls in payload_types().values() if cls.__module__ == "pack_msgs_py.payloads"}
    assert covered == suite


def test_stamps_survive_both_ways() -> None:
    """Seconds -> Time -> seconds is exact; Time -> seconds -> Time within float seconds' 0.24 us
    (the packer matches stamps to 1 us)."""
    from builtin_interfaces.msg import Time

    for sec, nanosec in [(1766527200, 123456789), (0, 0), (1766527200, 999999999), (5, 1), (1766527200, 0)]:
        seconds = time_to_seconds(Time(sec=sec, nanosec=nanosec))
        back = seconds_to_time(seconds)
        assert time_to_seconds(back) == seconds
        assert abs((back.sec - sec) * 1_000_000_000 + back.nanosec - nanosec) <= 240
    msg = to_msg(SAMPLES[1])
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec // 1000) == (1766527200, 123456)


def test_absent_values_have_their_documented_form() -> None:
    msg = to_msg(PACKED)
    assert (
        math.isnan(msg.md)
        and msg.ms_lt_md == PackedItemMsg.UNKNOWN
        and msg.twin_accepted == PackedItemMsg.YES
    )
    assert msg.chosen_from == PackedItemMsg.FROM_RULE
    reset = to_msg(ResetRequest(items=None))
    assert reset.sample_items and list(reset.items) == []
    assert to_msg(Order(items=("a",))).retries == PackOrder.Goal.DEFAULT
    # the defaults of a bare request are the payload's defaults: an empty box, keep an unstable drop
    assert from_msg(Reset.Request(), ResetRequest) == ResetRequest()
    assert from_msg(Place.Request(item="milk"), PlacementCommand).keep_if_unstable


@pytest.mark.parametrize(
    ("msg", "cls", "message"),
    [
        (
            Place.Request(item="milk", x=math.nan),
            PlacementCommand,
            "placement_command.x: expected a finite number",
        ),
        (Place.Request(item=""), PlacementCommand, "placement_command.item: expected a non-empty string"),
        (PackOrder.Goal(items=[]), Order, "order.items: expected at least 1 item"),
        (PackOrder.Goal(items=["apple", ""]), Order, "order.items[1]: expected a non-empty string"),
        (
            PackOrder.Goal(items=["apple"], verify=3),
            Order,
            "order.verify: expected DEFAULT (-1), 0 or 1, got 3",
        ),
        (PackOrder.Goal(items=["apple"], retries=-2), Order, "order.retries: expected DEFAULT (-1)"),
        (PackedItemMsg(item="a", ms_lt_md=5), PackedItem, "packed_item.ms_lt_md: expected UNKNOWN"),
        (PackedItemMsg(item="a", score=math.inf), PackedItem, "packed_item.score: expected a finite number"),
        (
            Reset.Request(),
            PlacementCommand,
            "placement_command: expected a pack_interfaces.srv._place.Place_Request",
        ),
    ],
)
def test_bad_fields_are_named(msg, cls, message: str) -> None:
    with pytest.raises(PayloadError) as err:
        from_msg(msg, cls)
    assert str(err.value).startswith(message), str(err.value)
