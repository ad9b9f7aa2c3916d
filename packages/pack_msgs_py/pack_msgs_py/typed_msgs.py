"""The payloads as pack_interfaces messages, both ways: the one place the two forms meet.

The payload dataclasses (``payloads``) stay the ROS-free model the core, the journals, the reports
and the tests use; on the wire the cell speaks the typed interfaces of ``pack_interfaces``
(``ros2 interface show pack_interfaces/msg/PackedItem``). ``to_msg(payload)`` and
``from_msg(msg, cls)`` convert one into the other; decoding builds the payload, so a received
message is validated like a JSON one and a bad field raises ``PayloadError`` naming it
(``placement_command.x: expected a finite number, got nan``).

Mappings that are not one to one: a stamp in float seconds is a builtin_interfaces/Time (split
into whole seconds and nanoseconds: seconds -> time -> seconds is exact, time -> seconds -> time
within the 0.24 us float seconds hold today); an
optional number is NaN when absent; an optional flag is an int8 UNKNOWN/NO/YES; a SAPIEN
(w, x, y, z) quaternion is a geometry_msgs/Quaternion; ``SceneState.seed`` None is ``seeded``
false; ``ResetRequest.items`` None (sampled) is ``sample_items`` true.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from pack_interfaces import msg as im
from pack_interfaces.action import PackOrder
from pack_interfaces.srv import Place, Present, Reset
from std_msgs.msg import Header

from .names import BOX_FRAME
from .node_support import stamp_seconds as time_to_seconds  # a Time as float seconds
from .payloads import (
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
from .stamps import to_time_msg as seconds_to_time  # float seconds as a Time (and back exactly)

__all__ = ["from_msg", "message_type", "seconds_to_time", "time_to_seconds", "to_msg"]

P = TypeVar("P", bound=Payload)

# --- field helpers ------------------------------------------------------------------------------


def _point(xyz: tuple[float, float, float]) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _xyz(p: Any) -> tuple[float, float, float]:
    return (p.x, p.y, p.z)


def _pose(position: tuple[float, float, float], wxyz: tuple[float, float, float, float]) -> Pose:
    w, x, y, z = (float(v) for v in wxyz)
    return Pose(position=_point(position), orientation=Quaternion(x=x, y=y, z=z, w=w))


def _wxyz(q: Quaternion) -> tuple[float, float, float, float]:
    return (q.w, q.x, q.y, q.z)


def _nan_if_none(value: float | None) -> float:
    return math.nan if value is None else float(value)


def _none_if_nan(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def _tri(flag: bool | None) -> int:
    return im.PackedItem.UNKNOWN if flag is None else (im.PackedItem.YES if flag else im.PackedItem.NO)


def _flag(value: int, path: str) -> bool | None:
    if value == im.PackedItem.UNKNOWN:
        return None
    if value in (im.PackedItem.NO, im.PackedItem.YES):
        return value == im.PackedItem.YES
    raise PayloadError(f"{path}: expected UNKNOWN (-1), NO (0) or YES (1), got {value}")


def _option(value: int, path: str) -> bool | None:
    """A goal's int8 option: -1 (the packer's setting), 0 or 1."""
    if value == PackOrder.Goal.DEFAULT:
        return None
    if value in (0, 1):
        return bool(value)
    raise PayloadError(f"{path}: expected DEFAULT (-1), 0 or 1, got {value}")


def _strings(values: Any) -> tuple[str, ...]:
    return tuple(str(v) for v in values)


# --- each payload: to a message and back ---------------------------------------------------------


def _scene_item_to(s: SceneItemState) -> im.SceneItem:
    return im.SceneItem(
        name=s.name,
        instance=s.instance,
        hard=s.hard,
        stackable=s.stackable,
        pose=_pose(s.position, s.quaternion_wxyz),
        size=Vector3(x=s.size[0], y=s.size[1], z=s.size[2]),
    )


def _scene_item_from(m: im.SceneItem) -> SceneItemState:
    return SceneItemState(
        name=m.name,
        instance=m.instance,
        hard=m.hard,
        stackable=m.stackable,
        position=_xyz(m.pose.position),
        quaternion_wxyz=_wxyz(m.pose.orientation),
        size=_xyz(m.size),
    )


def _scene_state_to(s: SceneState, frame_id: str = BOX_FRAME) -> im.SceneState:
    return im.SceneState(
        header=Header(stamp=seconds_to_time(s.stamp), frame_id=frame_id),
        items=[_scene_item_to(i) for i in s.items],
        seeded=s.seed is not None,
        seed=0 if s.seed is None else int(s.seed),
        generation=s.generation,
        request_id=s.request_id,
        error=s.error,
    )


def _scene_state_from(m: im.SceneState) -> SceneState:
    return SceneState(
        items=tuple(_scene_item_from(i) for i in m.items),
        seed=int(m.seed) if m.seeded else None,
        stamp=time_to_seconds(m.header.stamp),
        generation=m.generation,
        request_id=m.request_id,
        error=m.error,
    )


def _candidate_to(c: PlacementCandidate) -> im.PlacementCandidate:
    return im.PlacementCandidate(position=_point((c.x, c.y, c.z)), yaw=c.yaw, score=c.score)


def _candidate_from(m: im.PlacementCandidate) -> PlacementCandidate:
    return PlacementCandidate(x=m.position.x, y=m.position.y, z=m.position.z, yaw=m.yaw, score=m.score)


def _prediction_to(p: AffordancePrediction) -> im.AffordancePrediction:
    return im.AffordancePrediction(
        header=Header(stamp=seconds_to_time(p.scene_stamp), frame_id=p.frame_id),
        item_stamp=seconds_to_time(p.item_stamp),
        candidates=[_candidate_to(c) for c in p.candidates],
        scene_points=p.scene_points,
        item_points=p.item_points,
        checkpoint=p.checkpoint,
        seconds=p.seconds,
    )


def _prediction_from(m: im.AffordancePrediction) -> AffordancePrediction:
    return AffordancePrediction(
        scene_stamp=time_to_seconds(m.header.stamp),
        item_stamp=time_to_seconds(m.item_stamp),
        frame_id=m.header.frame_id,
        candidates=tuple(_candidate_from(c) for c in m.candidates),
        scene_points=int(m.scene_points),
        item_points=int(m.item_points),
        checkpoint=m.checkpoint,
        seconds=m.seconds,
    )


def _result_to(r: PlacementResult) -> im.PlacementResult:
    return im.PlacementResult(
        request_id=r.request_id,
        item=r.item,
        x=r.x,
        y=r.y,
        yaw=r.yaw,
        stable=r.stable,
        at_rest=r.at_rest,
        inside_box=r.inside_box,
        start_penetration=r.start_penetration,
        final_pose=_pose(r.final_position, r.final_quaternion_wxyz),
        drift_xy=r.drift_xy,
        rotation_change_deg=r.rotation_change_deg,
        support=r.support,
        error=r.error,
        kept=r.kept,
        physics_s=r.physics_s,
        render_s=r.render_s,
        outside=r.outside,
        supports=list(r.supports),
        touching=list(r.touching),
    )


def _result_from(m: im.PlacementResult) -> PlacementResult:
    return PlacementResult(
        request_id=m.request_id,
        item=m.item,
        x=m.x,
        y=m.y,
        yaw=m.yaw,
        stable=m.stable,
        at_rest=m.at_rest,
        inside_box=m.inside_box,
        start_penetration=m.start_penetration,
        final_position=_xyz(m.final_pose.position),
        final_quaternion_wxyz=_wxyz(m.final_pose.orientation),
        drift_xy=m.drift_xy,
        rotation_change_deg=m.rotation_change_deg,
        support=m.support,
        error=m.error,
        kept=m.kept,
        physics_s=m.physics_s,
        render_s=m.render_s,
        outside=m.outside,
        supports=_strings(m.supports),
        touching=_strings(m.touching),
    )


def _packed_to(i: PackedItem) -> im.PackedItem:
    return im.PackedItem(
        order_id=i.order_id,
        index=i.index,
        item=i.item,
        hard=i.hard,
        placed=i.placed,
        position=_point((i.x, i.y, i.z)),
        yaw=i.yaw,
        score=i.score,
        attempts=i.attempts,
        stable=i.stable,
        ms=_nan_if_none(i.ms),
        md=_nan_if_none(i.md),
        ms_lt_md=_tri(i.ms_lt_md),
        plausible=i.plausible,
        clause=i.clause,
        final_position=_point(i.final_position),
        present_s=i.present_s,
        predict_s=i.predict_s,
        place_s=i.place_s,
        sense_s=i.sense_s,
        total_s=i.total_s,
        error=i.error,
        checked=i.checked,
        chosen_rank=i.chosen_rank,
        rule_checked=i.rule_checked,
        chosen_from=i.chosen_from,
        twin_accepted=_tri(i.twin_accepted),
        twin_clause=i.twin_clause,
        verify_s=i.verify_s,
        twin_build_s=i.twin_build_s,
    )


def _packed_from(m: im.PackedItem) -> PackedItem:
    return PackedItem(
        order_id=m.order_id,
        index=int(m.index),
        item=m.item,
        hard=m.hard,
        placed=m.placed,
        x=m.position.x,
        y=m.position.y,
        z=m.position.z,
        yaw=m.yaw,
        score=m.score,
        attempts=int(m.attempts),
        stable=m.stable,
        ms=_none_if_nan(m.ms),
        md=_none_if_nan(m.md),
        ms_lt_md=_flag(m.ms_lt_md, "packed_item.ms_lt_md"),
        plausible=m.plausible,
        clause=m.clause,
        final_position=_xyz(m.final_position),
        present_s=m.present_s,
        predict_s=m.predict_s,
        place_s=m.place_s,
        sense_s=m.sense_s,
        total_s=m.total_s,
        error=m.error,
        checked=int(m.checked),
        chosen_rank=int(m.chosen_rank),
        rule_checked=int(m.rule_checked),
        chosen_from=m.chosen_from,
        twin_accepted=_flag(m.twin_accepted, "packed_item.twin_accepted"),
        twin_clause=m.twin_clause,
        verify_s=m.verify_s,
        twin_build_s=m.twin_build_s,
    )


def _order_result_to(r: OrderResult) -> im.OrderResult:
    return im.OrderResult(
        order_id=r.order_id,
        items=[_packed_to(i) for i in r.items],
        completed=r.completed,
        cancelled=r.cancelled,
        report_dir=r.report_dir,
        seconds=r.seconds,
        error=r.error,
    )


def _order_result_from(m: im.OrderResult) -> OrderResult:
    return OrderResult(
        order_id=m.order_id,
        items=tuple(_packed_from(i) for i in m.items),
        completed=m.completed,
        cancelled=m.cancelled,
        report_dir=m.report_dir,
        seconds=m.seconds,
        error=m.error,
    )


def _present_to(r: ItemRequest) -> Present.Request:
    return Present.Request(item=r.item, request_id=r.request_id)


def _present_from(m: Present.Request) -> ItemRequest:
    return ItemRequest(item=m.item, request_id=m.request_id)


def _place_to(c: PlacementCommand) -> Place.Request:
    return Place.Request(
        item=c.item, x=c.x, y=c.y, yaw=c.yaw, keep_if_unstable=c.keep_if_unstable, request_id=c.request_id
    )


def _place_from(m: Place.Request) -> PlacementCommand:
    return PlacementCommand(
        item=m.item, x=m.x, y=m.y, yaw=m.yaw, keep_if_unstable=m.keep_if_unstable, request_id=m.request_id
    )


def _reset_to(r: ResetRequest) -> Reset.Request:
    return Reset.Request(
        items=list(r.items or ()),
        sample_items=r.items is None,
        seed=r.seed,
        mode=r.mode,
        request_id=r.request_id,
    )


def _reset_from(m: Reset.Request) -> ResetRequest:
    return ResetRequest(
        seed=int(m.seed),
        items=None if m.sample_items else _strings(m.items),
        mode=m.mode,
        request_id=m.request_id,
    )


def _order_to(o: Order) -> PackOrder.Goal:
    default = PackOrder.Goal.DEFAULT
    return PackOrder.Goal(
        items=list(o.items),
        order_id=o.order_id,
        retries=default if o.retries is None else o.retries,
        verify=default if o.verify is None else int(o.verify),
    )


def _order_from(m: PackOrder.Goal) -> Order:
    if m.retries < PackOrder.Goal.DEFAULT:
        raise PayloadError(f"order.retries: expected DEFAULT (-1) or a count >= 0, got {m.retries}")
    return Order(
        items=_strings(m.items),
        order_id=m.order_id,
        retries=None if m.retries == PackOrder.Goal.DEFAULT else int(m.retries),
        verify=_option(m.verify, "order.verify"),
    )


_CODECS: dict[type[Payload], tuple[type, Callable[[Any], Any], Callable[[Any], Any]]] = {
    SceneState: (im.SceneState, _scene_state_to, _scene_state_from),
    SceneItemState: (im.SceneItem, _scene_item_to, _scene_item_from),
    PlacementCandidate: (im.PlacementCandidate, _candidate_to, _candidate_from),
    AffordancePrediction: (im.AffordancePrediction, _prediction_to, _prediction_from),
    PlacementResult: (im.PlacementResult, _result_to, _result_from),
    PackedItem: (im.PackedItem, _packed_to, _packed_from),
    OrderResult: (im.OrderResult, _order_result_to, _order_result_from),
    ItemRequest: (Present.Request, _present_to, _present_from),
    PlacementCommand: (Place.Request, _place_to, _place_from),
    ResetRequest: (Reset.Request, _reset_to, _reset_from),
    Order: (PackOrder.Goal, _order_to, _order_from),
}
"""Each payload class: its message class, payload -> message, message -> payload."""


def message_type(cls: type[Payload]) -> type:
    """The pack_interfaces message class that carries payload class ``cls``."""
    return _CODECS[cls][0]


def to_msg(payload: Payload) -> Any:
    """The payload as its pack_interfaces message (or service request, or action goal)."""
    try:
        return _CODECS[type(payload)][1](payload)
    except KeyError:
        raise TypeError(f"no pack_interfaces message for payload {type(payload).__name__}") from None


def from_msg(msg: Any, cls: type[P]) -> P:
    """Validate a received pack_interfaces message as payload class ``cls``; PayloadError names
    the bad field (a wrong message type too)."""
    msg_type, _, decode = _CODECS[cls]
    if not isinstance(msg, msg_type):
        expected = f"{msg_type.__module__}.{msg_type.__name__}"
        raise PayloadError(f"{cls.TYPE}: expected a {expected}, got {type(msg).__name__}")
    return decode(msg)
