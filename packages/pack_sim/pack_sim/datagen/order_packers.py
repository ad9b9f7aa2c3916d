"""Who packs model order prefixes: found by entry point, so pack_sim never imports the cell.

A dataset whose ``order_packer`` names a checkpoint (``path#sha``) has a share of its order
prefixes packed by that model through the cell's own placement loop, which lives in pack_cell,
a package above this one. pack_cell registers the packer under the entry-point group below
(``model = pack_cell.order_prefixes:ModelOrderPacker``); another package can register its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib.metadata import entry_points
from typing import Protocol

from pack_sim.datagen.dataset import DatasetError
from pack_sim.packing_sim import PackingSim

GROUP = "pack_sim.order_packers"
"""The entry-point group of order packers."""
DEFAULT = "model"
"""The packer datasets use: a checkpoint through the cell's placement loop (pack_cell)."""


class OrderPacker(Protocol):
    """Packs the items one after another into the sim's current box (a prefix of an order)."""

    def __init__(self, tag: str) -> None: ...

    @staticmethod
    def tag(checkpoint: str) -> str:
        """What the dataset config records of the checkpoint (``path#sha``)."""
        ...

    def pack(self, sim: PackingSim, items: Sequence[str], seed: int) -> None: ...


def order_packer_class(name: str = DEFAULT) -> type[OrderPacker]:
    """The registered order packer ``name``; DatasetError says which are installed."""
    found = {ep.name: ep for ep in entry_points(group=GROUP)}
    if name not in found:
        raise DatasetError(
            f"no order packer {name!r} is installed (entry points of {GROUP}: {sorted(found) or 'none'}); "
            "model order prefixes need the pack_cell package"
        )
    return found[name].load()
