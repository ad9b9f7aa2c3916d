"""Orders that go wrong, over DDS between separate processes on an isolated domain (issue 37, second
round): a torn journal line, bad orders, parameters set while the packer runs, and a resumed order
whose box was reset in between. Orders are PackOrder goals (issue 35); the packer's start-up orders
are answered on its latched result topic."""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
from action_msgs.msg import GoalStatus
from pack_interfaces.action import PackOrder

from pack_cell.order_journal import OrderJournal
from pack_cell.placement_loop import failed_item
from pack_msgs_py import (
    PACK_ITEM_RESULT_TOPIC,
    PACK_RESULT_TOPIC,
    SCENE_STATE_TOPIC,
    OrderResult,
    PackedItem,
    SceneState,
    command_qos,
    latched_qos,
)
from pack_sim.assets.catalogue import get_item

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

    from pack_cell.bringup import NodeProcess

pytestmark = pytest.mark.dds
pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures

WAIT_S = 240.0  # an item, a packer's start-up or an answer, on a loaded two-core machine


def _kill(node: NodeProcess) -> None:
    """SIGKILL: what a crash or a power cut does (no clean-up runs)."""
    assert node.proc is not None
    node.proc.send_signal(signal.SIGKILL)
    node.proc.wait(timeout=10)


def _answer(listener: Listener, call: Any, node: NodeProcess, cell: Cell) -> tuple[OrderResult, int]:
    """The result of a PackOrder goal and its final status (asserts it comes)."""
    try:
        return call.result(WAIT_S)
    except AssertionError as exc:
        raise AssertionError(f"{exc}: {cell.log(node)[-3000:]}") from None


def _indexes(items: list[PackedItem]) -> list[int]:
    return [i.index for i in items]


def test_a_torn_journal_line_neither_loses_an_item_nor_packs_one_twice(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """Item A: killed after two items, the journal's last line torn (half of the third item's record,
    as a kill mid-write leaves it), resumed, killed after the fourth, resumed: every item packed
    once, in order. It used to glue the third item's record onto the fragment, so the second resume
    went on by a count of records: results indexes [0, 1, 3, 3, 4], the third item lost, the fourth
    in the box twice; and the damaged line was never logged."""
    items = listener.collect_payloads(PackedItem, PACK_ITEM_RESULT_TOPIC, command_qos())
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    states = listener.collect_payloads(SceneState, SCENE_STATE_TOPIC, latched_qos())
    order = ["sugar_box", "apple", "cracker_box", "orange", "peach"]
    reports = tmp_path / "reports"
    args = dict(order=order, order_id="torn", report_dir=str(reports), heatmap_png=False)
    cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    first = cell.start("pack_cell.packer_node", **args)
    assert listener.spin_until(lambda: len(items) >= 2, WAIT_S), cell.log(first)[-3000:]
    _kill(first)
    journal = OrderJournal(reports / "torn")
    assert [i.index for i in journal.read().items] == [0, 1]
    torn = json.dumps(
        {"type": "packed_item", **failed_item("torn", 2, get_item("cracker_box"), "", 1.0).to_dict()}
    )
    torn_line = len(journal.path.read_bytes().splitlines()) + 1  # header, then intent and record per item
    with open(journal.path, "ab") as fh:  # the third item's record, cut short: it was not placed
        fh.write(torn[: len(torn) // 2].encode())

    second = cell.start("pack_cell.packer_node", name="packer_second", **args)
    assert listener.spin_until(lambda: 3 in _indexes(items), WAIT_S), cell.log(second)[-3000:]
    _kill(second)
    log = cell.log(second)
    assert f"{journal.path} line {torn_line}: damaged" in log, log[-3000:]
    assert "resuming after item 2/5" in log, log[-3000:]
    assert [i.index for i in journal.read().items] == [0, 1, 2, 3]

    third = cell.start("pack_cell.packer_node", name="packer_third", **args)
    assert listener.spin_until(lambda: bool(results), WAIT_S), cell.log(third)[-3000:]
    result = results[-1]
    assert [i.index for i in result.items] == [0, 1, 2, 3, 4], [(i.index, i.item) for i in result.items]
    assert [i.item for i in result.items] == order and result.completed, result.error
    assert "resuming after item 4/5" in cell.log(third)
    in_box = sorted(i.name for i in states[-1].items)
    assert in_box == sorted(order)  # each item once: none lost, none packed twice


BAD_ORDERS = {
    "empty items": (PackOrder.Goal(items=[], order_id="b1"), "order.items: expected at least 1 item"),
    "an empty item name": (
        PackOrder.Goal(items=["apple", ""], order_id="b2"),
        "order.items[1]: expected a non-empty string",
    ),
    "unknown item mid-order": (
        PackOrder.Goal(items=["apple", "durian", "lemon"], order_id="b3"),
        "order.items[1]: unknown item 'durian'",
    ),
    "items as a string": (  # rosidl sends a str's characters as the list (field checks are off)
        PackOrder.Goal(items="apple", order_id="b9"),
        "order.items[0]: unknown item 'a'",
    ),
    "a 1 MB item name": (
        PackOrder.Goal(items=["x" * 1_000_000], order_id="b4"),
        "order.items[0]: unknown item 'xxxx",
    ),
    "retries -2": (
        PackOrder.Goal(items=["apple"], order_id="b5", retries=-2),
        "order.retries: expected DEFAULT (-1) or a count >= 0, got -2",
    ),
    "retries over the limit": (
        PackOrder.Goal(items=["apple"], order_id="b6", retries=101),
        "order.retries: expected 0 to 100, got 101",
    ),
    "verify 3": (
        PackOrder.Goal(items=["apple"], order_id="b7", verify=3),
        "order.verify: expected DEFAULT (-1), 0 or 1, got 3",
    ),
    "an order id that is a path": (
        PackOrder.Goal(items=["apple"], order_id="../b8"),
        "order_id '../b8' must be a plain name",
    ),
}


def test_every_bad_order_gets_an_answer_and_a_good_one_is_still_packed(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """Item B: each bad PackOrder goal is answered with a result (goal aborted, nothing packed, no
    feedback) whose error names the field and carries the goal's order id, and the same answer is
    on the result topic (a bad order used to get no answer at all: its sender waited forever); no
    answer and no log line echoes the 1 MB item name; then a good order is packed.

    The JSON-only bad orders of the String topic cannot be sent any more: the type system refuses
    them at the sender (not JSON and version 99 have no typed form; an integer order id or a null
    item makes rclpy's serialisation of the goal raise TypeError before anything is sent). These are
    the bad goals that can be sent, each built as a raw goal message as a script that skips the
    Order payload would build it (the payload refuses to build the empty ones and verify 3)."""
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    reports = tmp_path / "reports"
    cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    packer = cell.start("pack_cell.packer_node", report_dir=str(reports), heatmap_png=False)
    assert listener.spin_until(lambda: "ready" in cell.log(packer), WAIT_S), cell.log(packer)[-3000:]
    for case, (goal, reason) in BAD_ORDERS.items():
        call = listener.send_goal(goal)
        answer, status = _answer(listener, call, packer, cell)
        assert status == GoalStatus.STATUS_ABORTED, (case, status)
        assert not answer.completed and not answer.cancelled and not answer.items, (case, answer)
        assert answer.order_id == goal.order_id and not call.feedback, (case, answer.order_id[:100])
        assert reason in answer.error, (case, answer.error)
        if case != "an order id that is a path":  # refused by the worker, as a used id would be
            assert answer.error.startswith("order rejected: "), (case, answer.error)
        assert len(answer.error) < 400, (case, len(answer.error))
        assert listener.spin_until(lambda o=goal.order_id: any(r.order_id == o for r in results), 30.0), case
        assert next(r for r in results if r.order_id == goal.order_id) == answer, case
    assert not reports.exists() and not (tmp_path / "b8").exists()  # no report folder for any of them
    good = listener.order(["apple"], "good")
    result, status = _answer(listener, good, packer, cell)
    assert result.order_id == "good" and result.completed and result.items[0].placed, result.error
    listener.spin_until(lambda: bool(good.feedback), 10.0)  # a topic: it may trail the result
    assert status == GoalStatus.STATUS_SUCCEEDED and good.progress == [(1, 1)], (status, good.progress)
    assert [i.item for i in good.feedback] == ["apple"] and good.feedback[0] == result.items[0]
    log = cell.log(packer)
    assert max(len(line) for line in log.splitlines()) < 1000 and "x" * 300 not in log
    assert "Traceback" not in log and packer.stop() == 0, log[-3000:]


def _set_parameters(listener: Listener, node: str, values: dict[str, Any]) -> list[Any]:
    """rclpy's SetParameters service of ``node``, called from the test's own node: one result per
    value, each set on its own (a refusal of one does not hide the others)."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = listener.main.create_client(SetParameters, f"/{node}/set_parameters")
    assert listener.spin_until(lambda: client.service_is_ready(), 60.0)
    out = []
    for name, value in values.items():
        future = client.call_async(
            SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        )
        assert listener.spin_until(future.done, 30.0), name
        out.append(future.result().results[0])
    return out


def test_parameters_set_while_the_packer_runs_are_applied_or_refused(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """Item C, over rclpy's SetParameters service from the test's node: report_dir, heatmap_png and
    retries are accepted and the next order runs with them (its report in the new folder, no
    heatmap PNG, the report's retries); what is read at start-up only (order) or read-only
    (verify) and an empty report_dir are refused with the reason. They used to be accepted and
    ignored: the report went to the old folder, with a heatmap per step."""
    cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    before, after = tmp_path / "before", tmp_path / "after"
    packer = cell.start("pack_cell.packer_node", report_dir=str(before), heatmap_png=True, retries=2)
    assert listener.spin_until(lambda: "ready" in cell.log(packer), WAIT_S), cell.log(packer)
    accepted = _set_parameters(
        listener, "packer_node", {"report_dir": str(after), "heatmap_png": False, "retries": 0}
    )
    assert all(r.successful for r in accepted), [r.reason for r in accepted]
    refused = _set_parameters(
        listener, "packer_node", {"order": ["apple"], "verify": False, "report_dir": ""}
    )
    assert not any(r.successful for r in refused), refused
    assert "read at start-up" in refused[0].reason and "not a folder" in refused[2].reason, refused
    result, status = _answer(listener, listener.order(["apple"], "c1"), packer, cell)
    assert (
        status == GoalStatus.STATUS_SUCCEEDED
        and result.completed
        and Path(result.report_dir) == (after / "c1").resolve()
    ), result
    assert not (before / "c1").exists()
    assert not list((after / "c1").glob("step_*.png")) and (after / "c1" / "packed_box.png").is_file()
    meta = json.loads((after / "c1" / "results.json").read_text())["meta"]
    assert meta["retries"] == 0 and meta["heatmap_png"] is False
    assert packer.stop() == 0, cell.log(packer)[-3000:]


def test_a_resumed_order_refuses_a_box_that_was_reset_in_between(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """Item D: killed after two of four items; a new packer packs a one-item order (which resets the
    box) and is sent the first order again with its id: it refuses to resume (it reset the box for
    the other order itself). A third packer, which knows nothing of that reset, refuses too: the
    scene cloud does not show the journalled items where the journal has them. Nothing is packed
    into the other order's box. It used to answer "resuming after item 2/4", completed 4/4, with
    the other order's item and two of this one's in the box."""
    items = listener.collect_payloads(PackedItem, PACK_ITEM_RESULT_TOPIC, command_qos())
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    states = listener.collect_payloads(SceneState, SCENE_STATE_TOPIC, latched_qos())
    order = ("sugar_box", "apple", "cracker_box", "orange")
    reports = tmp_path / "reports"
    cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    args = dict(report_dir=str(reports), heatmap_png=False)
    first = cell.start("pack_cell.packer_node", order=list(order), order_id="d1", **args)
    assert listener.spin_until(lambda: len(items) >= 2, WAIT_S), cell.log(first)[-3000:]
    _kill(first)
    journalled = OrderJournal(reports / "d1").read().items
    assert [i.index for i in journalled] == [0, 1]

    # started with their orders as parameters: a killed packer's order subscription lingers in
    # discovery for a while, so a publisher could match it and send into nothing
    second = cell.start(
        "pack_cell.packer_node", name="packer_second", order=["peach"], order_id="other", **args
    )
    assert listener.spin_until(lambda: bool(results), WAIT_S), cell.log(second)[-3000:]
    other = results[-1]
    assert other.order_id == "other" and other.completed, other.error
    refused, status = _answer(listener, listener.order(order, "d1"), second, cell)
    assert refused.order_id == "d1" and not refused.completed and status == GoalStatus.STATUS_ABORTED, refused
    assert "the box is not the one its journal describes" in refused.error, refused.error
    assert "reset or packed the box for order 'other'" in refused.error, refused.error
    _kill(second)

    n = len(results)
    third = cell.start("pack_cell.packer_node", name="packer_third", order=list(order), order_id="d1", **args)
    assert listener.spin_until(lambda: len(results) > n, WAIT_S), cell.log(third)[-3000:]
    refused = results[-1]
    assert refused.order_id == "d1" and not refused.completed, refused
    assert "is not where the journal has it" in refused.error, refused.error
    assert [i.name for i in states[-1].items] == ["peach"]  # nothing packed
    assert [i.index for i in OrderJournal(reports / "d1").read().items] == [0, 1]  # the journal as it was
    assert third.stop() == 0, cell.log(third)[-3000:]


def test_a_burst_of_goals_gets_an_answer_for_every_one(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """Every command is answered (issue 16) holds for goals too: 30 goals sent at once from one
    client (each of an unknown item, so each is answered at once with the reason) get 30 goal
    responses and 30 results. The String order topic queued them (keep all); with rclpy's default
    service QoS (keep last 10) about 12 of 30 were answered and the rest lost, their senders waiting
    forever: the packer's action services keep all (command_qos). The client keeps all too (with
    rclpy's default its own response queue drops all but the last 10 answers of a burst)."""
    from rclpy.action import ActionClient

    from pack_msgs_py import PACK_ORDER_ACTION

    packer = cell.start("pack_cell.packer_node", report_dir=str(tmp_path / "reports"))
    assert listener.spin_until(lambda: "ready" in cell.log(packer), WAIT_S), cell.log(packer)[-3000:]
    q = command_qos()
    client = ActionClient(
        listener.main,
        PackOrder,
        PACK_ORDER_ACTION,
        goal_service_qos_profile=q,
        result_service_qos_profile=q,
        cancel_service_qos_profile=q,
    )
    assert listener.spin_until(client.server_is_ready, 60.0), cell.log(packer)[-3000:]
    goals = [client.send_goal_async(PackOrder.Goal(items=["durian"], order_id=f"g{k}")) for k in range(30)]
    listener.spin_until(lambda: all(g.done() for g in goals), 60.0)
    assert [k for k, g in enumerate(goals) if not g.done()] == [], "goals never answered"
    results = [g.result().get_result_async() for g in goals]
    assert listener.spin_until(lambda: all(r.done() for r in results), 60.0)
    for k, r in enumerate(results):
        answer = r.result().result.result
        assert answer.order_id == f"g{k}" and "order.items[0]: unknown item 'durian'" in answer.error
    assert packer.stop() == 0, cell.log(packer)[-3000:]
