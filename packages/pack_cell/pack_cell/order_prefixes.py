"""Order prefixes packed by a model: the boxes the cell really passes through, its mistakes included.

The rule planner packs an order the way the rule wants, so a model trained only on its prefixes
never sees the states its own mistakes lead to. Data generation (pack_sim.datagen) asks for
prefixes packed by a checkpoint when a dataset's ``order_packer`` names one: each item goes where
the model puts it through the cell's own placement loop (thesis algorithm 1, the best point, no
retries), and stays where it came to rest. pack_sim imports this module only for such datasets.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

from pack_affordance.checkpoint import resolve_checkpoint
from pack_affordance.inference import AffordancePredictor
from pack_cell.placement_loop import BoxFull, place_item
from pack_cell.sim_cell import YAWS, SimCell
from pack_sim.packing_sim import PackingSim


def checkpoint_tag(checkpoint: str) -> str:
    """``path#sha`` for a dataset config: the checkpoint and the first 16 hex digits of its sha256,
    so a dataset says exactly which model packed it."""
    path = resolve_checkpoint(checkpoint)
    return f"{path.resolve()}#{hashlib.sha256(path.read_bytes()).hexdigest()[:16]}"


class ModelOrderPacker:
    """Packs order prefixes with one checkpoint (loaded once per worker process)."""

    def __init__(self, tag: str, threads: int = 1) -> None:
        path, _, sha = tag.partition("#")
        got = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
        if sha and got != sha:
            raise ValueError(
                f"order packer {path} has changed since the dataset was configured ({got} != {sha})"
            )
        self.predictor = AffordancePredictor(path, threads=threads)

    def pack(self, sim: PackingSim, items: Sequence[str], seed: int) -> None:
        """Place the items one after another into the sim's current box; an item that comes to
        rest outside the box is taken out (as the cell does) and the order goes on."""
        cell = SimCell(sim, self.predictor, YAWS, top_k=1)
        for i, item in enumerate(items):
            try:
                place_item(cell, i, item, retries=0, seed=seed + i)
            except BoxFull:
                continue
