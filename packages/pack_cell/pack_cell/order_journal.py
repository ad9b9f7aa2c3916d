"""An order's journal: every item's result on disk the moment it lands, so no crash loses an order.

``<report folder>/journal.jsonl`` holds one JSON object per line, each written, flushed and
fsync'd before the packer moves on: first the order (its items, the reset, the simulator's
generation), then one ``packed_item`` per item, then ``finished``. The report is rendered from
it; a packer killed at any point leaves every finished item here, and a restarted packer resumes
the order from it. A line cut short by a kill is ignored (and reported) when the journal is read.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pack_msgs_py.payloads import PackedItem, PayloadError

JOURNAL = "journal.jsonl"


class JournalError(ValueError):
    """A journal that cannot be used (another order's, unreadable); the message says why."""


@dataclass
class JournalState:
    """What a journal says about its order."""

    header: dict[str, Any]
    items: list[PackedItem] = field(default_factory=list)
    finished: bool = False
    damaged_lines: int = 0  # lines cut short by a kill, ignored

    @property
    def order(self) -> tuple[str, ...]:
        return tuple(self.header["items"])


class OrderJournal:
    """Appends to and reads one order's journal file."""

    def __init__(self, folder: str | Path) -> None:
        self.path = Path(folder) / JOURNAL

    def exists(self) -> bool:
        return self.path.is_file()

    def start(self, header: dict[str, Any]) -> None:
        """Begin a new journal (the folder must not have one: a reused order_id is refused)."""
        if self.exists():
            raise JournalError(f"{self.path} exists: that order id was used before")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._append({"type": "order", **header})

    def add_item(self, item: PackedItem) -> None:
        self._append({"type": "packed_item", **item.to_dict()})

    def finish(self, summary: dict[str, Any]) -> None:
        self._append({"type": "finished", **summary})

    def _append(self, record: dict[str, Any]) -> None:
        line = json.dumps(record, allow_nan=False) + "\n"
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())

    def read(self) -> JournalState:
        try:
            lines = self.path.read_text(encoding="utf-8").splitlines(keepends=True)
        except OSError as exc:
            raise JournalError(f"cannot read {self.path}: {exc}") from exc
        records, damaged = [], 0
        for line in lines:
            try:
                if not line.endswith("\n"):
                    raise ValueError("cut short")
                records.append(json.loads(line))
            except ValueError:
                damaged += 1
        if not records or records[0].get("type") != "order" or "items" not in records[0]:
            raise JournalError(f"{self.path} does not start with its order")
        state = JournalState({k: v for k, v in records[0].items() if k != "type"}, damaged_lines=damaged)
        for r in records[1:]:
            if r.get("type") == "packed_item":
                body = {k: v for k, v in r.items() if k != "type"}
                try:
                    state.items.append(
                        PackedItem.from_dict({"type": PackedItem.TYPE, "version": PackedItem.VERSION, **body})
                    )
                except PayloadError as exc:
                    raise JournalError(f"{self.path}: a bad item record: {exc}") from exc
            elif r.get("type") == "finished":
                state.finished = True
        return state
