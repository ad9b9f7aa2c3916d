"""An order's journal after a kill mid-write, and the check that a box is the one a journal describes
(issue 37, items A and D). The box check builds real simulated boxes and reads them through the
twin, from the rendered cloud only."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from pack_cell.box_record import BoxRecord
from pack_cell.order_journal import MIN_FITNESS, OrderJournal, box_problem, record_json
from pack_cell.placement_loop import failed_item
from pack_msgs_py.payloads import PackedItem
from pack_sim.assets.catalogue import get_item

ORDER = ["sugar_box", "cracker_box", "apple", "orange", "peach"]
RELEASES = (
    ("sugar_box", -0.1, -0.08, 0.0),
    ("cracker_box", 0.09, 0.07, math.pi / 2),
    ("apple", 0.1, -0.12, 0.0),
)


def _item(index: int, name: str, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> PackedItem:
    """A placed item of the order, released at (x, y, yaw)."""
    failed = failed_item("o", index, get_item(name), "", 1.0)
    return dataclasses.replace(failed, placed=True, x=x, y=y, yaw=yaw, stable=True, attempts=1)


def _journal(tmp_path: Path, logged: list[str], n: int = 3) -> OrderJournal:
    """A journal of ORDER with its first ``n`` items, logging into ``logged``."""
    journal = OrderJournal(tmp_path, logged.append)
    journal.start({"order_id": "o", "items": ORDER, "reset": "no", "reset_items": []})
    for k in range(n):
        journal.add_item(_item(k, ORDER[k]))
    return journal


def _fragment(index: int) -> bytes:
    """What a kill mid-write leaves of an item's record: its first half, no newline."""
    line = json.dumps({"type": "packed_item", **_item(index, ORDER[index]).to_dict()})
    return line[: len(line) // 2].encode()


def test_a_torn_last_record_is_logged_and_never_written_onto(tmp_path: Path) -> None:
    """Three items, then half of the fourth's record (a kill mid-write): reading names the file and
    the line and says where to go on; the next record is written on a line of its own (it used to
    be glued onto the fragment, so that item was lost from the journal)."""
    logged: list[str] = []
    journal = _journal(tmp_path, logged)
    with open(journal.path, "ab") as fh:
        fh.write(_fragment(3))
    state = journal.read()
    assert [i.index for i in state.items] == [0, 1, 2] and state.next_index == 3
    assert len(logged) == 1 and f"{journal.path} line 5: damaged" in logged[0], logged
    assert state.damaged == logged
    journal.add_item(_item(3, ORDER[3]))
    assert any("line 5: cut off a record cut short" in line for line in logged), logged
    again = journal.read()
    assert [i.index for i in again.items] == [0, 1, 2, 3] and again.next_index == 4
    assert not again.damaged
    assert all(json.loads(line) for line in journal.path.read_text().splitlines())


def test_a_resumed_order_goes_on_at_the_first_index_not_journalled(tmp_path: Path) -> None:
    """A journal as a packer that resumed by a count of records left it: the record of item 3
    glued onto a fragment (damaged), item 4 twice. What to pack next is item 3 (the first index
    it does not hold), and item 4 is held once: never 'four records, so go on at item 5'."""
    logged: list[str] = []
    journal = _journal(tmp_path, logged)
    with open(journal.path, "ab") as fh:
        fh.write(_fragment(3))
    for k in (3, 4, 4):  # appended as the packer did before: onto the fragment, then by count
        with open(journal.path, "a") as fh:
            fh.write(json.dumps({"type": "packed_item", **_item(k, ORDER[k]).to_dict()}) + "\n")
    state = journal.read()
    assert [i.index for i in state.items] == [0, 1, 2, 4] and state.next_index == 3
    assert any("line 5: damaged" in line for line in logged), logged
    assert any("line 7: item 5 journalled again, ignored" in line for line in logged), logged


def test_the_journal_holds_the_record_of_the_box_it_started_from(tmp_path: Path) -> None:
    """The header keeps the cell's record of the box at the order's start; with the order's placed
    items it is the record the box should match when the order resumes."""
    before = BoxRecord(("orange",))
    before.release("lemon", 0.1, 0.1, 0.0)
    journal = OrderJournal(tmp_path)
    journal.start({"order_id": "o", "items": ORDER, "box_record": record_json(before, True)})
    journal.add_item(_item(0, "sugar_box", -0.1, -0.08, 0.5))
    journal.add_item(failed_item("o", 1, get_item("cracker_box"), "no prediction", 1.0))
    state = journal.read()
    record = state.record()
    assert record.reset_items == ("orange",) and state.record_complete
    assert [(r.name, r.x, r.y, r.yaw) for r in record.releases] == [
        ("lemon", 0.1, 0.1, 0.0),
        ("sugar_box", -0.1, -0.08, 0.5),
    ]


def _released(sim) -> BoxRecord:
    """Release RELEASES into an empty box; the record of them."""
    sim.reset(7, [], "semantic")
    record = BoxRecord()
    for name, x, y, yaw in RELEASES:
        assert sim.place(name, x, y, yaw).stable
        record.release(name, x, y, yaw)
    return record


def _twin(sim, record: BoxRecord):
    from pack_cell.twin import BoxTwin

    return BoxTwin.build(sim.observe(seed=0, instances=False).cloud.xyz, record, sim.library, sim.world.box)


def test_the_box_the_journal_describes_passes_and_others_are_named(sim) -> None:
    """From the rendered cloud and the record alone: the box as recorded passes; one with an item
    the record lacks fails on the unexplained columns (when the record is complete); one reset
    since (another order's item in it) and one without a recorded item fail on the items the
    cloud does not show."""
    record = _released(sim)
    assert box_problem(_twin(sim, record), True) == ""
    sim.place("orange", -0.1, 0.12, 0.0)  # put in by hand: the record does not have it
    extra = _twin(sim, record)
    assert "does not record" in box_problem(extra, True) and box_problem(extra, False) == ""
    sim.reset(7, [], "semantic")
    sim.place("peach", -0.12, -0.12, 0.0)  # another order's box
    problem = box_problem(_twin(sim, record), True)
    assert problem.count("is not where the journal has it") >= 2, problem
    sim.reset(7, [], "semantic")
    for name, x, y, yaw in RELEASES[:2]:
        sim.place(name, x, y, yaw)
    problem = box_problem(_twin(sim, record), True)
    assert problem.startswith("apple@2 is not where the journal has it") and f"< {MIN_FITNESS}" in problem


def test_a_journal_that_is_only_a_torn_header_is_logged_and_starts_anew(tmp_path: Path) -> None:
    """A kill while the order's own record was written leaves half of it and no item (items are
    journalled after it): the damaged line is logged, the file removed and the order starts anew.
    Reading it refused the order for good ("does not start with its order"). A journal with a
    whole first line is left alone, however damaged the rest."""
    logged: list[str] = []
    journal = OrderJournal(tmp_path, logged.append)
    header = json.dumps({"type": "order", "order_id": "o", "items": ORDER, "reset": "no"})
    journal.path.write_text(header[: len(header) // 2])
    assert journal.discard_torn_header() and not journal.exists()
    assert len(logged) == 1 and f"{journal.path} line 1: damaged" in logged[0], logged
    assert "starts anew" in logged[0] and header[:20] in logged[0]
    journal.start({"order_id": "o", "items": ORDER, "reset": "no"})
    journal.add_item(_item(0, ORDER[0]))
    assert [i.index for i in journal.read().items] == [0]
    with open(journal.path, "ab") as fh:
        fh.write(_fragment(1))
    assert not journal.discard_torn_header() and journal.exists()
    journal.path.write_bytes(b"")  # killed before a byte of it was written
    assert journal.discard_torn_header() and not journal.exists()


def test_a_drop_journalled_as_an_intent_is_found_in_the_box_or_placed_again(sim, tmp_path: Path) -> None:
    """Item 4: a kill between a drop and its journal line left an item in the box that the journal
    did not explain, and the resumed order refused the box. Each drop is journalled first (an
    intent: index, name, x, y, yaw); on resume the twin, built from the rendered cloud with the
    intent's release added, looks for the item: not dropped, it is not found (placed again);
    dropped, it is found and journalled as packed, judged from the cloud, and the box passes."""
    from pack_cell.order_journal import Intent, recovered_item
    from pack_cell.twin import BoxTwin
    from pack_msgs_py.payloads import PlacementCommand

    logged: list[str] = []
    journal = OrderJournal(tmp_path, logged.append)
    journal.start(
        {"order_id": "o", "items": ORDER, "reset": "no", "box_record": record_json(BoxRecord(), True)}
    )
    sim.reset(7, [], "semantic")
    for k, (name, x, y, yaw) in enumerate(RELEASES[:2]):
        assert sim.place(name, x, y, yaw).stable
        journal.add_item(_item(k, name, x, y, yaw))
    name, x, y, yaw = RELEASES[2]
    journal.add_intent(2, PlacementCommand(item=name, x=x, y=y, yaw=yaw, request_id="o/2/1"))
    state = journal.read()
    assert state.pending_intent == Intent(2, name, x, y, yaw, "o/2/1") and state.next_index == 2

    def with_intent() -> BoxTwin:
        record = state.record()
        record.release(name, x, y, yaw)
        return _twin(sim, record)

    assert recovered_item("o", state.pending_intent, with_intent(), sim.library, sim.world.box) is None
    assert box_problem(_twin(sim, state.record()), True) == ""  # not dropped: the journal's box

    assert sim.place(name, x, y, yaw).stable  # dropped, then killed before its record
    assert "does not record" in box_problem(_twin(sim, state.record()), True)  # what was refused
    twin = with_intent()
    item = recovered_item("o", state.pending_intent, twin, sim.library, sim.world.box)
    assert item is not None and item.placed and item.stable and (item.index, item.item) == (2, name)
    assert (item.x, item.y, item.yaw, item.attempts) == (x, y, yaw, 1) and "recovered on resume" in item.error
    assert math.dist(item.final_position[:2], (x, y)) < 0.02 and item.clause and item.md is not None
    assert box_problem(twin, True) == ""
    journal.add_item(item)
    again = journal.read()
    assert (
        again.pending_intent is None
        and again.next_index == 3
        and box_problem(_twin(sim, again.record()), True) == ""
    )

    with open(journal.path, "a") as fh:  # an intent for an item the order does not have there
        fh.write(
            json.dumps({"type": "intent", "index": 3, "item": "durian", "x": 0, "y": 0, "yaw": 0}) + "\n"
        )
    assert journal.read().pending_intent is None
    assert any("line 6: item 'durian' at index 3 is not the order's, ignored" in line for line in logged), (
        logged
    )
