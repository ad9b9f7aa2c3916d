"""What a full disk or a kill does to an order's files, over DDS between separate processes (issue
37): figures and a report that cannot be written never turn a packed order into an aborted one,
and a journal that is only a torn first line is a new order, not a refused one.

A full disk is simulated where the packer writes each file first, its staging folder
(``<reports>/.staging/<order_id>``, order_report.ReportFolder): a folder standing where a figure or
the report is to be written makes writing it fail with an OSError, as ENOSPC would, while the
journal (written straight into the report folder) still works.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from action_msgs.msg import GoalStatus

from pack_cell.order_journal import JOURNAL, OrderJournal
from pack_cell.order_report import STAGING
from pack_msgs_py import PACK_RESULT_TOPIC, OrderResult, latched_qos

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

    from pack_cell.bringup import NodeProcess

pytestmark = pytest.mark.dds
DDS_DOMAIN_ID = 1 + os.getpid() % 4  # 1..4 (test_cell_intent_dds: 5..9; the others: 10 and up)
pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures, on DDS_DOMAIN_ID

WAIT_S = 240.0  # an item, a packer's start-up or an answer, on a loaded two-core machine


def _packer(cell: Cell, listener: Listener, reports: Path) -> tuple[NodeProcess, list]:
    """sim, affordance and packer nodes (heatmap figures on), and the packer's latched results."""
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    packer = cell.start("pack_cell.packer_node", report_dir=str(reports), heatmap_png=True)
    assert listener.spin_until(lambda: "ready" in cell.log(packer), WAIT_S), cell.log(packer)[-3000:]
    return packer, results


def _order(
    listener: Listener, cell: Cell, packer: NodeProcess, results: list, items: tuple[str, ...], order_id: str
) -> OrderResult:
    """Send the order as a PackOrder goal: its result, after one feedback per item; the same
    result is on the latched result topic."""
    call = listener.order(items, order_id)
    result, status = call.result(WAIT_S)
    assert result.order_id == order_id, (result, cell.log(packer)[-3000:])
    assert status == (GoalStatus.STATUS_SUCCEEDED if result.completed else GoalStatus.STATUS_ABORTED)
    listener.spin_until(lambda: len(call.feedback) >= len(items), 10.0)  # a topic: it may trail the result
    assert [i.item for i in call.feedback] == list(items) == [i.item for i in result.items]
    assert call.progress == [(k + 1, len(items)) for k in range(len(items))], call.progress
    assert listener.spin_until(lambda: any(r.order_id == order_id for r in results), 30.0)
    assert next(r for r in results if r.order_id == order_id) == result
    return result


def _unwritable(reports: Path, order_id: str, *names: str) -> None:
    """Make writing these files of the order's report fail (a folder where each file goes)."""
    for name in names:
        (reports / STAGING / order_id / name).mkdir(parents=True)


def test_figures_or_a_report_that_cannot_be_written_leave_the_order_packed(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """Every figure unwritable: the order is answered completed with its item, the error names the
    figures, the journal is finished and the report lists the item. The report unwritable too: the
    answer is still the truth (completed, the item), its error says the report was not written and
    where every item is. Both used to be answered "aborted after 1 of 1 items: IsADirectoryError"
    with the journal left unfinished, though the item was placed and journalled."""
    reports = tmp_path / "reports"
    packer, results = _packer(cell, listener, reports)

    _unwritable(reports, "figs", "step_01_apple.png", "packed_box.png")
    result = _order(listener, cell, packer, results, ("apple",), "figs")
    assert result.completed and [(i.item, i.placed) for i in result.items] == [("apple", True)], result
    assert "2 figure(s) not written" in result.error and "aborted" not in result.error, result.error
    folder = reports / "figs"
    assert Path(result.report_dir) == folder.resolve() and OrderJournal(folder).read().finished
    saved = json.loads((folder / "results.json").read_text())
    assert [i["item"] for i in saved["items"]] == ["apple"] and saved["meta"]["figures"] == []
    assert "| 1 | apple |" in (folder / "report.md").read_text()

    _unwritable(reports, "nofile", "results.json", "report.md", "step_01_lemon.png")
    result = _order(listener, cell, packer, results, ("lemon",), "nofile")
    assert result.completed and [(i.item, i.placed) for i in result.items] == [("lemon", True)], result
    assert "the report not written" in result.error and "aborted" not in result.error, result.error
    assert f"every item is in {reports / 'nofile' / JOURNAL}" in result.error, result.error
    journal = OrderJournal(reports / "nofile").read()
    assert journal.finished and [i.item for i in journal.items] == ["lemon"]

    log = cell.log(packer)
    assert "Traceback" not in log and "aborted" not in log, log[-3000:]
    assert packer.stop() == 0, log[-3000:]


def test_a_journal_that_is_only_a_torn_first_line_is_packed_as_a_new_order(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """A kill while the packer wrote the order's own record (the journal's first line) leaves half
    of it, and nothing was packed. Sent again, the order is packed as a new one and the damaged
    line is logged; it used to be refused ("does not start with its order") for good."""
    reports = tmp_path / "reports"
    header = json.dumps({"type": "order", "order_id": "torn", "items": ["peach"], "reset": "no"})
    (reports / "torn").mkdir(parents=True)
    (reports / "torn" / JOURNAL).write_text(header[: len(header) // 2])
    packer, results = _packer(cell, listener, reports)
    result = _order(listener, cell, packer, results, ("peach",), "torn")
    assert result.completed and [i.item for i in result.items] == ["peach"], result.error
    journal = OrderJournal(reports / "torn").read()
    assert journal.finished and not journal.damaged and [i.item for i in journal.items] == ["peach"]
    log = cell.log(packer)
    assert f"{reports / 'torn' / JOURNAL} line 1: damaged" in log and "starts anew" in log, log[-3000:]
    assert packer.stop() == 0, log[-3000:]
