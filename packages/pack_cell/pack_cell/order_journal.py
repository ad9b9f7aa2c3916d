"""An order's journal: every item's result on disk the moment it lands, so no crash loses an order.

``<report folder>/journal.jsonl`` holds one JSON object per line, each written, flushed and
fsync'd before the packer moves on: first the order (its items, the reset, the simulator's
generation, the cell's record of the box it starts from), then per item an ``intent`` before each
drop (write-ahead: the item index, the name and the commanded x, y, yaw) and its ``packed_item``,
then ``finished``. The report is rendered from it; a packer killed at any point leaves every
finished item here, and a restarted packer resumes the order from it.

A kill between a drop and its ``packed_item`` leaves an intent with no result, and the item may be
in the box. The resumed order reconciles it from the scene cloud, never the simulator's state
(``recovered_item``): the twin, built from the cloud and the journal's record with the intent's
release added, looks for the item where the command would have left it; found (it fits the cloud
at least ``MIN_FITNESS``), it is journalled as packed, judged where the twin located it; not
found, it was never dropped (or was taken out again) and is placed again.

A kill mid-write leaves a last line without its newline: a fragment. Reading logs every damaged
line (the file and the line number) and ignores it; the next append first cuts a fragment off, so
a record is never glued onto one (which made it unreadable, and its item lost). A resumed order
goes on with the items whose indexes the journal does not hold, never from a count of records. A
journal that is only a fragment (the order's own record cut short) holds nothing packed: it is
logged and removed, and the order starts as a new one (``discard_torn_header``).
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pack_cell.box_record import BoxRecord, Release
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.payloads import PackedItem, PayloadError, PlacementCommand

if TYPE_CHECKING:
    from pack_cell.twin import BoxTwin
    from pack_sim.assets.item_library import ItemLibrary

JOURNAL = "journal.jsonl"
ECHO_CHARS = 80
"""Characters of a damaged line quoted in its log line."""


class JournalError(ValueError):
    """A journal that cannot be used (another order's, unreadable); the message says why."""


def clip(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters, saying how long it was (for log lines and answers)."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


@dataclass(frozen=True)
class Intent:
    """A drop the packer commanded, journalled before it (write-ahead): the order's item ``index``,
    its name and the commanded pose (box frame, the command's x, y and yaw)."""

    index: int
    item: str
    x: float
    y: float
    yaw: float
    request_id: str = ""

    @property
    def attempt(self) -> int:
        """Which attempt at the item it was (the request id's last part, ``order/index/attempt``)."""
        last = self.request_id.rsplit("/", 1)[-1]
        return int(last) if last.isdigit() and int(last) > 0 else 1

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> Intent:
        """From its journal record; ValueError naming what is wrong."""
        try:
            intent = cls(
                int(record["index"]),
                str(record["item"]),
                float(record["x"]),
                float(record["y"]),
                float(record["yaw"]),
                str(record.get("request_id", "")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"a bad intent record: {exc!r}") from exc
        if not all(math.isfinite(v) for v in (intent.x, intent.y, intent.yaw)):
            raise ValueError("a bad intent record: its pose is not finite")
        return intent


@dataclass
class JournalState:
    """What a journal says about its order: its header and the items it holds, by index."""

    header: dict[str, Any]
    items: list[PackedItem] = field(default_factory=list)  # in index order, one per index
    finished: bool = False
    damaged: list[str] = field(default_factory=list)  # why each ignored line was ignored
    pending_intent: Intent | None = None  # the last commanded drop with no result line

    @property
    def order(self) -> tuple[str, ...]:
        return tuple(self.header["items"])

    @property
    def damaged_lines(self) -> int:
        return len(self.damaged)

    @property
    def indexes(self) -> set[int]:
        return {i.index for i in self.items}

    @property
    def next_index(self) -> int:
        """The first item of the order the journal does not hold: where a resumed order goes on."""
        done = self.indexes
        return next((k for k in range(len(self.order)) if k not in done), len(self.order))

    def record(self) -> BoxRecord:
        """The cell's record of the box as the journal describes it: the record the order started
        from (its reset's items, earlier releases) and every item of it the cell left in the box."""
        start = self.header.get("box_record") or {}
        try:
            record = BoxRecord(tuple(map(str, start.get("reset_items", self.header.get("reset_items", ())))))
            record.releases = [
                Release(str(n), float(x), float(y), float(a)) for n, x, y, a in start.get("releases", ())
            ]
        except (AttributeError, TypeError, ValueError) as exc:
            raise JournalError(f"the journal's record of the box is unreadable: {exc}") from exc
        for item in self.items:
            if item.placed:
                record.release(item.item, item.x, item.y, item.yaw)
        return record

    @property
    def record_complete(self) -> bool:
        """Whether that record is all the box held: the order began from a reset the packer
        commanded (else the box may hold items put in before the packer knew of it)."""
        return bool((self.header.get("box_record") or {}).get("complete", False))


def record_json(record: BoxRecord, complete: bool) -> dict[str, Any]:
    """A BoxRecord as the journal's header stores it (``complete``: see JournalState)."""
    return {
        "reset_items": list(record.reset_items),
        "releases": [[r.name, r.x, r.y, r.yaw] for r in record.releases],
        "complete": complete,
    }


class OrderJournal:
    """Appends to and reads one order's journal file. ``log`` takes each damaged line's warning
    (default: this module's logger)."""

    def __init__(self, folder: str | Path, log: Callable[[str], None] | None = None) -> None:
        self.path = Path(folder) / JOURNAL
        self.log = log or logging.getLogger(__name__).warning

    def exists(self) -> bool:
        return self.path.is_file()

    def discard_torn_header(self) -> bool:
        """A journal without one whole line: its first record, the order, was cut short (a kill
        while it was written) or never written. Nothing was packed for the order then (an item is
        journalled only after the order), so the order is new: the damaged line is logged and the
        file removed, and the order starts anew. True if it did; a journal with a whole first
        line is left to ``read``."""
        try:
            data = self.path.read_bytes()
        except OSError:  # none, or unreadable: read() says why
            return False
        if b"\n" in data:
            return False
        self.log(
            f"{self.path} line 1: damaged (the order's record cut short: no newline), ignored: "
            f"{clip(data.decode(errors='replace'), ECHO_CHARS)!r}; nothing was packed for it, "
            "so the order starts anew"
        )
        self.path.unlink()
        return True

    def start(self, header: dict[str, Any]) -> None:
        """Begin a new journal (the folder must not have one: a reused order_id is refused)."""
        if self.exists():
            raise JournalError(f"{self.path} exists: that order id was used before")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._append({"type": "order", **header})

    def add_intent(self, index: int, command: PlacementCommand) -> None:
        """Before a drop: the commanded placement of the order's item ``index`` (write-ahead)."""
        self._append(
            {
                "type": "intent",
                "index": index,
                "item": command.item,
                "x": command.x,
                "y": command.y,
                "yaw": command.yaw,
                "request_id": command.request_id,
            }
        )

    def add_item(self, item: PackedItem) -> None:
        self._append({"type": "packed_item", **item.to_dict()})

    def finish(self, summary: dict[str, Any]) -> None:
        self._append({"type": "finished", **summary})

    def _append(self, record: dict[str, Any]) -> None:
        line = (json.dumps(record, allow_nan=False) + "\n").encode()
        with open(self.path, "ab+") as fh:
            self._cut_fragment(fh)
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())

    def _cut_fragment(self, fh: Any) -> None:
        """Cut off a last line without its newline (a kill mid-write), so the next record starts a
        line of its own; the fragment was already reported (and ignored) when the journal was read."""
        size = fh.seek(0, os.SEEK_END)
        if size == 0:
            return
        fh.seek(size - 1)
        if fh.read(1) == b"\n":
            return
        fh.seek(0)
        data = fh.read()
        keep = data.rfind(b"\n") + 1
        line = data.count(b"\n") + 1
        fh.truncate(keep)
        os.fsync(fh.fileno())
        self.log(
            f"{self.path} line {line}: cut off a record cut short ({size - keep} bytes) before appending"
        )

    def read(self) -> JournalState:
        try:
            data = self.path.read_bytes()
        except OSError as exc:
            raise JournalError(f"cannot read {self.path}: {exc}") from exc
        lines = data.split(b"\n")
        records: list[tuple[int, dict[str, Any]]] = []
        damaged: list[str] = []
        for number, raw in enumerate(lines, start=1):
            last = number == len(lines)
            if last and not raw:
                break  # the newline of the last record
            try:
                if last:
                    raise ValueError("cut short: no newline")
                record = json.loads(raw.decode())
                if not isinstance(record, dict):
                    raise ValueError("not a JSON object")
                records.append((number, record))
            except ValueError as exc:  # UnicodeDecodeError and JSONDecodeError too
                why = f"{self.path} line {number}: damaged ({clip(str(exc), ECHO_CHARS)}), ignored: "
                damaged.append(why + repr(clip(raw.decode(errors="replace"), ECHO_CHARS)))
        for why in damaged:
            self.log(why)
        if not records or records[0][1].get("type") != "order" or "items" not in records[0][1]:
            raise JournalError(f"{self.path} does not start with its order")
        header = {k: v for k, v in records[0][1].items() if k != "type"}
        state = JournalState(header, damaged=damaged)
        by_index: dict[int, PackedItem] = {}
        intents: list[Intent] = []
        for number, r in records[1:]:
            if r.get("type") == "intent":
                try:
                    intent = Intent.from_record(r)
                    if not 0 <= intent.index < len(state.order) or intent.item != state.order[intent.index]:
                        raise ValueError(f"item {intent.item!r} at index {intent.index} is not the order's")
                except ValueError as exc:
                    self.log(f"{self.path} line {number}: {clip(str(exc), ECHO_CHARS)}, ignored")
                    continue
                intents.append(intent)
            elif r.get("type") == "packed_item":
                item = self._item(number, r)
                if not 0 <= item.index < len(state.order):
                    raise JournalError(
                        f"{self.path} line {number}: item index {item.index} outside the order "
                        f"of {len(state.order)}"
                    )
                if item.index in by_index:  # written by a packer that resumed by a count
                    self.log(f"{self.path} line {number}: item {item.index + 1} journalled again, ignored")
                    continue
                by_index[item.index] = item
            elif r.get("type") == "finished":
                state.finished = True
        state.items = [by_index[k] for k in sorted(by_index)]
        pending = [i for i in intents if i.index not in by_index]
        state.pending_intent = pending[-1] if pending and not state.finished else None
        return state

    def _item(self, number: int, record: dict[str, Any]) -> PackedItem:
        body = {k: v for k, v in record.items() if k != "type"}
        try:
            return PackedItem.from_dict({"type": PackedItem.TYPE, "version": PackedItem.VERSION, **body})
        except PayloadError as exc:
            raise JournalError(f"{self.path} line {number}: a bad item record: {exc}") from exc


MIN_FITNESS = 0.5
"""A recorded item that fits the scene cloud worse than this where the twin looked for it is not in
the box. Measured on simulated boxes the cell packed (2 to 8 items): a recorded item fits 0.95-1.0
(0.52 at worst, once, in a crowded box); in a box reset since, some recorded item fits below 0.3 in
nearly every case. An item the twin keeps under one released onto it (how "covered") is not judged:
the camera cannot see it."""
MAX_UNKNOWN_COLUMNS = 20
"""1 cm columns of the box that no recorded item explains, at most (20 cm^2, about a third of an
apple's top seen from above; an unrecorded kiwi shows 26, a cracker box 330; a box the journal
describes shows none, up to 14 and once 53 in crowded boxes, where the twin misplaces an item)."""


def box_problem(twin: BoxTwin, record_complete: bool) -> str:
    """Why the box in the twin (built from the scene cloud and the journal's record) is not the box
    the journal describes, or "": a recorded item is missing (it fits the cloud worse than
    MIN_FITNESS, or no place fits it at all), or the box holds more than MAX_UNKNOWN_COLUMNS columns
    the record does not explain (only judged when the record is complete: the order began from a
    reset the packer commanded)."""
    problems = [
        f"{loc.instance} is not where the journal has it (fitness {loc.fitness:.2f} < {MIN_FITNESS})"
        for loc in twin.located
        if loc.how != "covered" and loc.fitness < MIN_FITNESS
    ]
    problems += [f"{instance} is nowhere in the scene cloud" for instance in twin.unlocated]
    unknown = len(twin.unknown_columns)
    if record_complete and unknown > MAX_UNKNOWN_COLUMNS:
        problems.append(
            f"{unknown} cm^2 of the box hold something the journal does not record "
            f"(at most {MAX_UNKNOWN_COLUMNS})"
        )
    return "; ".join(problems)


def recovered_item(
    order_id: str, intent: Intent, twin: BoxTwin, library: ItemLibrary, box: BoxSpec
) -> PackedItem | None:
    """The intent's item as packed if the twin found it in the box, else None (place it again).

    ``twin`` is built from the scene cloud and the journal's record with the intent's release
    added last. The item is found where it fits the cloud at least MIN_FITNESS, where the twin let
    it come to rest from the command or, rolled away, among what nothing else explains; one the
    twin could only keep where it was (``covered``: an item on it, which nothing released after it
    can be) is not found. Found, it is judged where the twin located it, by the rule and MS / MD
    against the twin's other items, like every placement (``judgement.judge_placement``); its
    ``error`` notes that it was recovered."""
    from pack_cell.judgement import judge_placement
    from pack_cell.placement_loop import failed_item
    from pack_sim.plausibility import expected_rest

    loc = twin.located[-1] if twin.located else None  # the record's last release: the intent's
    if loc is None or loc.name != intent.item or loc.how == "covered" or loc.fitness < MIN_FITNESS:
        return None
    spec = library.spec(intent.item)
    scene = [s for s in twin.scene_items if s.instance != loc.instance]
    pose = loc.pose
    rest = expected_rest(spec.size, (pose.x, pose.y), pose.yaw, scene, box)
    outcome = {
        "final_position": (pose.x, pose.y, pose.z),
        "final_quaternion_wxyz": (math.cos(pose.yaw / 2), 0.0, 0.0, math.sin(pose.yaw / 2)),
        "support": rest.supports[0],
        "supports": rest.supports,
        "touching": rest.touching,
        "stable": True,
    }
    j = judge_placement(spec, (intent.x, intent.y), outcome, scene, box)
    note = (
        f"recovered on resume: dropped before a kill, found in the scene cloud (fitness "
        f"{loc.fitness:.2f}, {'where commanded' if loc.how == 'release' else 'moved from where commanded'})"
    )
    base = failed_item(order_id, intent.index, spec, note, 0.0)
    return replace(
        base,
        placed=True,
        x=intent.x,
        y=intent.y,
        z=float(pose.z),
        yaw=intent.yaw,
        attempts=intent.attempt,
        stable=True,
        ms=j.distances.ms,
        md=j.distances.md,
        ms_lt_md=j.distances.ms_lt_md,
        plausible=j.plausible,
        clause=j.clause,
        final_position=(float(pose.x), float(pose.y), float(pose.z)),
    )
