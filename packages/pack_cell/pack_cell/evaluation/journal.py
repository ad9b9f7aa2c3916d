"""The evaluation's journal: every rates scene and whole order written down as it lands.

The rates and orders sections run for most of an hour on two cores. Each result row goes to
`<out>/journal.jsonl` (one JSON line, flushed and synced). A row is one placer's: its unit names
the placer and, for a model, its checkpoint's bytes ('rates/held_out/17/developed@3f9c...'), and
the line's key names what every row shares: the setup (box, seed, retries, threads...) and the
evaluation, model and simulator source code. Rerunning the same command into the same --out then
runs only the rows that are missing, so a crash or a kill costs what was in flight, not the run;
and evaluating a new developed checkpoint into the same --out reruns only its own rows (the
baseline, random and oracle placements are the same placements). Lines under another key (changed
code) are ignored and recomputed; a line cut off by a kill does not parse and is ignored too.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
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


def journal_key(setup: dict, checkpoints: Mapping[str, str | Path]) -> str:
    """Digest of the setup but its checkpoints (their bytes tag their placers' rows) and the code."""
    shared = {k: v for k, v in setup.items() if k not in checkpoints}
    h = hashlib.sha256(json.dumps(shared, sort_keys=True).encode())
    h.update(source_digest().encode())
    return h.hexdigest()[:32]


def checkpoint_tags(checkpoints: Mapping[str, str | Path]) -> dict[str, str]:
    """Each model's tag for its rows: the first 16 hex digits of its checkpoint's sha256."""
    return {
        name: hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16] for name, path in checkpoints.items()
    }


class Journal:
    """Result rows by unit name ('rates/held_out/17/oracle', 'orders/developed@3f9c.../3:apple-...').

    ``tags``: the models' checkpoint tags (checkpoint_tags), by model name; a placer built on a
    model ('developed+retries') carries its model's tag."""

    def __init__(self, path: str | Path, key: str, tags: Mapping[str, str] | None = None) -> None:
        self.path, self.key, self.tags = Path(path), key, dict(tags or {})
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

    def placer(self, name: str) -> str:
        """The placer's name in its units: 'oracle', 'developed+retries@3f9c...'."""
        tag = self.tags.get(name.split("+")[0])
        return f"{name}@{tag}" if tag else name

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


class NoJournal:
    """A Journal that keeps nothing (a section run on its own, a test): every unit runs."""

    def placer(self, name: str) -> str:
        return name

    def collect(
        self, units: Sequence[str], run: Callable[[list[int]], Iterable[dict]], desc: str
    ) -> list[dict]:
        bar = tqdm(run(list(range(len(units)))), total=len(units), desc=desc, leave=False)
        return list(bar)
