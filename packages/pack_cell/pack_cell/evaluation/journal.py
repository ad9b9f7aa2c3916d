"""The evaluation's journal: every rates scene and whole order written down as it lands.

The rates and orders sections run for most of an hour on two cores. Each result row goes to
`<out>/journal.jsonl` (one JSON line, flushed and synced) under a key that names everything that
decides the numbers: the setup (checkpoint paths, box, seed, retries, threads...), the checkpoints'
bytes and the evaluation, model and simulator source code. Rerunning the same command into the same
--out then runs only the rows that are missing, so a crash or a kill costs what was in flight, not
the run. Lines under another key (a new checkpoint, changed code) are ignored and recomputed; a line
cut off by a kill does not parse and is ignored too.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from tqdm import tqdm

JOURNAL = "journal.jsonl"


def source_digest() -> str:
    """sha256 over the sources of the packages an evaluation row depends on."""
    import pack_affordance
    import pack_cell
    import pack_sim

    h = hashlib.sha256()
    for package in (pack_affordance, pack_cell, pack_sim):
        root = Path(package.__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def journal_key(setup: dict, checkpoints: Sequence[str | Path]) -> str:
    """Digest of the setup, the checkpoints' bytes and the code."""
    h = hashlib.sha256(json.dumps(setup, sort_keys=True).encode())
    for path in checkpoints:
        h.update(hashlib.sha256(Path(path).read_bytes()).digest())
    h.update(source_digest().encode())
    return h.hexdigest()[:32]


class Journal:
    """Result rows by unit name ('rates/held_out/17', 'orders/developed/3:apple-lemon-...')."""

    def __init__(self, path: str | Path, key: str) -> None:
        self.path, self.key = Path(path), key
        self.rows: dict[str, dict] = {}
        self.reused = 0
        if self.path.is_file():
            for line in self.path.read_text().splitlines():
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    continue  # the line a kill cut off
                if isinstance(entry, dict) and entry.get("key") == key:
                    self.rows[str(entry["unit"])] = entry["row"]

    def put(self, unit: str, row: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps({"key": self.key, "unit": unit, "row": row})
        with open(self.path, "a") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.rows[unit] = row

    def collect(
        self,
        units: Sequence[str],
        run: Callable[[list[int]], Iterable[dict]],
        desc: str,
    ) -> list[dict]:
        """The rows of units, in order: journalled ones as they are, the others from run(positions
        of the missing units), which yields their rows in that order as they land."""
        missing = [k for k, unit in enumerate(units) if unit not in self.rows]
        self.reused += len(units) - len(missing)
        bar = tqdm(total=len(units), initial=len(units) - len(missing), desc=desc, leave=False)
        with bar:
            for k, row in zip(missing, run(missing)):
                self.put(units[k], row)
                bar.update()
        return [self.rows[unit] for unit in units]


def unjournalled(units: Sequence[str], run: Callable[[list[int]], Iterable[dict]], desc: str) -> list[dict]:
    """Journal.collect without a journal (a section run on its own, a test)."""
    bar = tqdm(run(list(range(len(units)))), total=len(units), desc=desc, leave=False)
    return list(bar)
