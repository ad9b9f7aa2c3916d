"""What one catalogue item is: its labels, size, mass and look (``ItemSpec``), and how item names are
spelt (``apple~7``: variant 7 of the apple family).

Its own module so the catalogue and the variants both build on it without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from pack_sim.geometry import footprint_radius

ShapeKind = Literal[
    "box", "cylinder", "bottle", "sphere", "ellipsoid", "pear", "strawberry", "banana", "bag", "mesh"
]
RGB = tuple[int, int, int]


class UnknownItemError(KeyError):
    """Raised for an item name that is not in the catalogue; the message lists the known names."""

    def __str__(self) -> str:  # KeyError would otherwise print the repr with quotes
        return str(self.args[0])


@dataclass(frozen=True)
class ItemSpec:
    """One catalogue entry: labels, physical size and mass, and how to draw it."""

    name: str
    hard: bool
    stackable: bool
    size: tuple[float, float, float]  # x, y, z extents of the resting pose (m)
    mass: float  # kg
    shape: ShapeKind
    colors: tuple[RGB, ...]  # base colour first, then print / accent colours
    novel: bool = False  # held out of training data
    ycb_id: str = ""  # YCB folder name (e.g. "003_cracker_box") for the real-model loader
    friction: float = 0.6
    extra: dict[str, float] = field(default_factory=dict)  # shape-specific parameters
    mesh_path: str = ""  # a user's own mesh file (catalogue file), instead of the generator
    mesh_pose: str = "auto"  # auto (most stable resting pose), upright (own up axis), as_is, "rx,ry,rz" deg
    mesh_scale: float = 1.0  # metres per mesh unit

    @property
    def label(self) -> str:
        """Human-readable labels, e.g. 'hard stackable'."""
        return label_text(self.hard, self.stackable)

    @property
    def height(self) -> float:
        return self.size[2]

    @property
    def footprint_radius(self) -> float:
        return footprint_radius(self.size)


def label_text(hard: bool, stackable: bool) -> str:
    """The table 2.1 labels as text, e.g. 'hard stackable'."""
    return f"{'hard' if hard else 'soft'} {'stackable' if stackable else 'nonstackable'}"


VARIANT_SEPARATOR = "~"
"""``apple~7``: variant 7 of the apple family (see pack_sim.assets.variants)."""


def family_of(name: str) -> str:
    """``apple~7`` -> ``apple``; a family name stays as it is."""
    return name.split(VARIANT_SEPARATOR, 1)[0]
