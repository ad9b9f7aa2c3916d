"""Order prefixes packed by a model: the boxes the cell really passes through, its mistakes included.

The rule planner packs an order the way the rule wants, so a model trained only on its prefixes
never sees the states its own mistakes lead to. Data generation (pack_sim.datagen) asks for
prefixes packed by a checkpoint when a dataset's ``order_packer`` names one: each item goes where
the model puts it through the cell's own placement loop (thesis algorithm 1, the best point, no
retries), and stays where it came to rest. pack_sim finds this class through the entry point
``model`` of the group ``pack_sim.order_packers`` (pack_cell's setup.py), so it never imports
pack_cell: the packages' imports run one way.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

from pack_affordance.inference.predictor import AffordancePredictor
from pack_affordance.network.checkpoint import resolve_checkpoint
from pack_cell.placement_loop import PlacementFailed, box_full, cell_step, pack_order
from pack_cell.sim_cell import SimCell
from pack_msgs_py.payloads import PackedItem
from pack_sim.packing_sim import PackingSim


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

    @staticmethod
    def tag(checkpoint: str) -> str:
        """``path#sha`` for a dataset config: the checkpoint and the first 16 hex digits of its
        sha256, so a dataset says exactly which model packed it."""
        path = resolve_checkpoint(checkpoint)
        return f"{path.resolve()}#{hashlib.sha256(path.read_bytes()).hexdigest()[:16]}"

    def pack(self, sim: PackingSim, items: Sequence[str], seed: int) -> None:
        """Place the items one after another into the sim's current box; an item that comes to
        rest outside the box is taken out (as the cell does) and the order goes on (no stop: a
        prefix is a box state, not an order a customer waits for)."""
        cell = SimCell(sim, self.predictor)

        def place(i: int, name: str) -> PackedItem:
            item, _step = cell_step(cell, "prefix", i, name, retries=0, seed=seed + i)
            if not item.placed and not box_full(item):  # not the box's doing: the scene is not built
                raise PlacementFailed(f"order prefix: {name}: {item.error}")
            return item

        pack_order(items, place)
