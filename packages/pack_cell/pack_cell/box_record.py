"""The cell's own record of one box: what a reset it commanded put in, and what it released since.

A real cell knows no more than this about its box besides what the camera shows: it cannot read a
simulator's state. The twin (``pack_cell.twin``) is built from this record and the latest scene
cloud, so the packer node and the in-process cell keep one each, updated by the placement loop
after every release the cell leaves in the box.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Release:
    """One item the cell let go of at a pose (its command, not where it came to rest)."""

    name: str
    x: float
    y: float
    yaw: float


@dataclass
class BoxRecord:
    """Names the last reset put in (their poses unknown) and the releases since, in order."""

    reset_items: tuple[str, ...] = ()
    releases: list[Release] = field(default_factory=list)

    def reset(self, items: Sequence[str] = ()) -> None:
        """A reset the cell commanded: the box holds these items now, nothing released."""
        self.reset_items = tuple(items)
        self.releases = []

    def release(self, name: str, x: float, y: float, yaw: float) -> None:
        """The cell released ``name`` at (x, y, yaw) and left it in the box."""
        self.releases.append(Release(name, float(x), float(y), float(yaw)))

    @property
    def count(self) -> int:
        return len(self.reset_items) + len(self.releases)
