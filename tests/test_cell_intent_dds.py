"""A packer killed between a drop and its journal line, over DDS between separate processes (issue
37): the packer journals each commanded drop first (an intent), and a resumed order reconciles an
intent that has no result from the scene cloud through the twin, never the simulator's state.

The box and the journal are made here as a packer killed right after its third drop (or right
before it) leaves them: the simulator's own reset and place topics fill the box, and the journal
holds the order, the first two items and the third's intent. Then a packer is sent the order.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from pack_cell.box_record import BoxRecord
from pack_cell.order_journal import OrderJournal, record_json
from pack_cell.placement_loop import failed_item
from pack_msgs_py import (
    PACK_RESULT_TOPIC,
    PLACE_SERVICE,
    RESET_SERVICE,
    SCENE_STATE_TOPIC,
    OrderResult,
    PlacementCommand,
    PlacementResult,
    SceneState,
    latched_qos,
)
from pack_msgs_py.typed_msgs import from_msg
from pack_sim.assets.catalogue import get_item

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

pytestmark = pytest.mark.dds
DDS_DOMAIN_ID = 5 + os.getpid() % 5  # 5..9 (test_cell_report_disk_full: 1..4; the others: 10 and up)
pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures, on DDS_DOMAIN_ID

WAIT_S = 240.0  # an item, a packer's start-up or an answer, on a loaded two-core machine
ORDER = ["sugar_box", "cracker_box", "apple", "orange"]
DROPS = (  # where the first three items were commanded (stable drops into an empty box)
    ("sugar_box", -0.1, -0.08, 0.0),
    ("cracker_box", 0.09, 0.07, math.pi / 2),
    ("apple", 0.1, -0.12, 0.0),
)


def _killed_packer_left(cell: Cell, listener: Listener, reports: Path, dropped: bool) -> OrderJournal:
    """An empty box with the first two items dropped, and the third if ``dropped``, through the
    simulator's own reset and place services, as a packer does; the journal of order "i1" with its
    first two items and the third's intent (no result line)."""
    from pack_interfaces.srv import Place, Reset

    node = cell.start("pack_sim.sim_node")
    assert listener.spin_until(lambda: "ready in" in cell.log(node), 180.0), cell.log(node)
    reset = listener.call(Reset, RESET_SERVICE, Reset.Request(seed=7, request_id="i1/reset"))
    state = from_msg(reset.state, SceneState)
    assert state.error == "" and not state.items, state
    for k, (name, x, y, yaw) in enumerate(DROPS[: 3 if dropped else 2]):
        request = Place.Request(item=name, x=x, y=y, yaw=yaw, request_id=f"i1/{k}/1", keep_if_unstable=True)
        result = from_msg(listener.call(Place, PLACE_SERVICE, request).result, PlacementResult)
        assert result.kept and result.stable and not result.error, result
    journal = OrderJournal(reports / "i1")
    journal.start(
        {
            "order_id": "i1",
            "items": ORDER,
            "reset": "seed 7, items []",
            "reset_items": [],
            "generation": state.generation,
            "started": 0.0,
            "box_record": record_json(BoxRecord(), True),
        }
    )
    for k, (name, x, y, yaw) in enumerate(DROPS[:2]):
        placed = failed_item("i1", k, get_item(name), "", 1.0)
        journal.add_item(dataclasses.replace(placed, placed=True, x=x, y=y, yaw=yaw, stable=True, attempts=1))
    name, x, y, yaw = DROPS[2]
    journal.add_intent(2, PlacementCommand(item=name, x=x, y=y, yaw=yaw, request_id="i1/2/1"))
    return journal


def _resume(cell: Cell, listener: Listener, reports: Path) -> tuple[OrderResult, str, SceneState]:
    """A packer sent order i1 again (as a start-up parameter): its answer, its log, the box after."""
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    states = listener.collect_payloads(SceneState, SCENE_STATE_TOPIC, latched_qos())
    cell.start("pack_affordance.affordance_node")
    packer = cell.start(
        "pack_cell.packer_node", order=ORDER, order_id="i1", report_dir=str(reports), heatmap_png=False
    )
    assert listener.spin_until(lambda: bool(results), WAIT_S), cell.log(packer)[-3000:]
    log = cell.log(packer)
    assert packer.stop() == 0 and "Traceback" not in log, log[-3000:]
    return results[-1], log, states[-1]


def test_an_item_dropped_before_the_kill_is_found_and_journalled_not_refused(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """The third item is in the box, its journal line missing: the resumed packer finds it in the
    scene cloud where it was commanded, journals it as packed and packs the fourth; every item
    once in the box. It used to refuse the box ("not resumed: ... 40 cm^2 of the box hold
    something the journal does not record")."""
    reports = tmp_path / "reports"
    journal = _killed_packer_left(cell, listener, reports, dropped=True)
    result, log, box = _resume(cell, listener, reports)
    assert result.completed and [i.item for i in result.items] == ORDER, result.error
    recovered = result.items[2]
    assert recovered.placed and "recovered on resume" in recovered.error, recovered
    assert (recovered.x, recovered.y) == pytest.approx(DROPS[2][1:3])
    assert "item 3 (apple) was commanded to" in log and "journalled as packed" in log, log[-3000:]
    assert sorted(s.name for s in box.items) == sorted(ORDER)  # each once: none lost, none twice
    state = journal.read()
    assert state.finished and [i.index for i in state.items] == [0, 1, 2, 3]


def test_an_item_not_dropped_before_the_kill_is_placed_again(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """The intent journalled, the kill before the drop: the resumed packer does not find the third
    item in the scene cloud and places it again; every item once in the box."""
    reports = tmp_path / "reports"
    _killed_packer_left(cell, listener, reports, dropped=False)
    result, log, box = _resume(cell, listener, reports)
    assert result.completed and [i.item for i in result.items] == ORDER, result.error
    assert "recovered" not in result.items[2].error
    assert "item 3 (apple) was commanded to" in log and "not in the box: placing it again" in log, log[-3000:]
    assert sorted(s.name for s in box.items) == sorted(ORDER)
