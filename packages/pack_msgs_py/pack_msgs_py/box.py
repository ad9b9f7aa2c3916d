"""The carton box: one specification for every node of the cell (simulator, camera, packer, model).

The box frame (``BOX_FRAME``) has its origin at the centre of the inner floor, z up, x and y along
the walls. A cell packs one box size at a time; the simulator builds it, the camera crops to it,
the packer clips drops into it and the figures draw it, all from this one dataclass (its values
come from the cell's config file, ``pack_cell/config/cell.yaml``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

__all__ = [
    "DEFAULT_BOX",
    "BoxSpec",
    "PositionOutsideBoxError",
    "box_from_parameters",
    "box_parameter_table",
    "box_parameters",
]


class PositionOutsideBoxError(ValueError):
    """A requested placement position that is not inside the box's inner floor."""


@dataclass(frozen=True)
class BoxSpec:
    """The open carton: inner size, wall and floor thickness (m), cardboard colour (rgb 0..1)."""

    inner_x: float = 0.4
    inner_y: float = 0.4
    inner_z: float = 0.3
    wall: float = 0.005
    floor: float = 0.005
    color: tuple[float, float, float] = (0.72, 0.55, 0.36)

    def __post_init__(self) -> None:
        sizes = (self.inner_x, self.inner_y, self.inner_z, self.wall, self.floor)
        if not all(math.isfinite(v) and v > 0 for v in sizes):
            raise ValueError(f"box sizes must be finite and positive, got {sizes}")
        if len(self.color) != 3 or not all(0.0 <= c <= 1.0 for c in self.color):
            raise ValueError(f"box color must be three values in [0, 1], got {self.color}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> BoxSpec:
        """From a config mapping (e.g. the ``box:`` section of cell.yaml); unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown box key(s) {unknown}; known: {sorted(known)}")
        return cls(**{k: tuple(float(c) for c in v) if k == "color" else float(v) for k, v in values.items()})

    @property
    def half_x(self) -> float:
        return self.inner_x / 2

    @property
    def half_y(self) -> float:
        return self.inner_y / 2

    def contains_xy(self, x: float, y: float, margin: float = 0.0) -> bool:
        return abs(x) <= self.half_x - margin and abs(y) <= self.half_y - margin

    def check_inside(self, x: float, y: float) -> None:
        if not (math.isfinite(x) and math.isfinite(y)) or not self.contains_xy(x, y):
            raise PositionOutsideBoxError(
                f"position ({x:.3f}, {y:.3f}) is outside the box floor "
                f"(|x| <= {self.half_x:.3f}, |y| <= {self.half_y:.3f} m in the box frame)"
            )

    def clip_xy(self, x: float, y: float) -> tuple[float, float]:
        """A scene point may lie on a wall top; a drop position must be inside the inner walls."""
        return min(max(float(x), -self.half_x), self.half_x), min(max(float(y), -self.half_y), self.half_y)


DEFAULT_BOX = BoxSpec()
"""The default carton (BoxSpec's field defaults): what a function given no box uses, and what the
cell config's empty ``box:`` section means. The one way to say "the default box"."""


def box_parameters(box: BoxSpec) -> dict[str, Any]:
    """The box as node parameters (``box.inner_x`` ...), what the bring-ups pass to every node."""
    return {
        f"box.{f.name}": (list(getattr(box, f.name)) if f.name == "color" else getattr(box, f.name))
        for f in fields(box)
    }


BOX_PARAMETER_MEANINGS = {
    "box.inner_x": "Inner size along x (m).",
    "box.inner_y": "Inner size along y (m).",
    "box.inner_z": "Inner height (m).",
    "box.wall": "Wall thickness (m).",
    "box.floor": "Floor thickness (m).",
    "box.color": "Cardboard colour (rgb, 0..1).",
}
"""What each ``box.*`` parameter means (``ros2 param describe``, docs/cell.md)."""


def box_parameter_table() -> tuple[Any, ...]:
    """The ``box.*`` rows of a node's parameter table (read-only: the box does not change at run time)."""
    from .node_support import Param

    return tuple(
        Param(name, value, BOX_PARAMETER_MEANINGS[name], read_only=True)
        for name, value in box_parameters(DEFAULT_BOX).items()
    )


def box_from_parameters(values: Mapping[str, Any]) -> BoxSpec:
    """The BoxSpec from a node's declared ``box.*`` parameter values."""
    return BoxSpec.from_mapping(
        {k.removeprefix("box."): v for k, v in values.items() if k.startswith("box.")}
    )
