"""Footprint geometry in the box frame, free of SAPIEN: what the rule, the generator and figures share.

An item's footprint is its x/y extent in its resting pose (catalogue sizes), turned by its yaw.
The box itself is ``pack_msgs_py.box.BoxSpec``; yaw and quaternion maths is ``pack_msgs_py.poses``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pack_msgs_py.box import BoxSpec


def footprint_radius(size: Sequence[float]) -> float:
    """Half the footprint diagonal: the largest horizontal reach from the item's centre."""
    return 0.5 * (size[0] ** 2 + size[1] ** 2) ** 0.5


def footprint_half_extents(size: Sequence[float], yaw: float) -> tuple[float, float]:
    """Half extents along box x and y of an item's footprint turned by yaw."""
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    return 0.5 * (c * size[0] + s * size[1]), 0.5 * (s * size[0] + c * size[1])


def in_corner(xy: Sequence[float], size: Sequence[float], yaw: float, box: BoxSpec, tolerance: float) -> bool:
    """The footprint touches (within tolerance) one x wall and one y wall."""
    hx, hy = footprint_half_extents(size, yaw)
    gap_x = box.half_x - (abs(xy[0]) + hx)
    gap_y = box.half_y - (abs(xy[1]) + hy)
    return gap_x <= tolerance and gap_y <= tolerance
