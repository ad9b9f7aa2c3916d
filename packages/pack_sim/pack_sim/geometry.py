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


RIM_TOLERANCE = 0.05
"""How far an item's top may stand above the rim and still count as in the box (m)."""


def outside_reason(
    box: BoxSpec, position: Sequence[float], height: float, support: str = "floor"
) -> str | None:
    """Why an item resting at ``position`` (bottom centre) is not in the box, or None if it is:
    over or beyond a wall, resting on a wall or the ground, below the floor, or its top more than
    RIM_TOLERANCE above the rim."""
    x, y, z = (float(v) for v in position[:3])
    if not box.contains_xy(x, y):
        return f"rests at ({x:+.3f}, {y:+.3f}), outside the walls"
    if support in ("wall", "ground"):
        return f"rests on the {support}"
    if z < -box.floor:
        return f"rests below the floor (z {z:+.3f} m)"
    if z + height > box.inner_z + RIM_TOLERANCE:
        return f"its top is {z + height - box.inner_z:.3f} m above the rim"
    return None


def wall_gaps(xy: Sequence[float], size: Sequence[float], yaw: float, box: BoxSpec) -> tuple[float, float]:
    """The footprint's gaps (m) to the nearer x wall and the nearer y wall."""
    hx, hy = footprint_half_extents(size, yaw)
    return box.half_x - (abs(xy[0]) + hx), box.half_y - (abs(xy[1]) + hy)


def in_corner(xy: Sequence[float], size: Sequence[float], yaw: float, box: BoxSpec, tolerance: float) -> bool:
    """The footprint touches (within tolerance) one x wall and one y wall."""
    return max(wall_gaps(xy, size, yaw, box)) <= tolerance


def footprint_corners(xy: Sequence[float], size: Sequence[float], yaw: float) -> np.ndarray:
    """The four corners (4, 2) of an item's footprint rectangle at ``xy`` turned by ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(xy[:2], dtype=float)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-18), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _separated(a: np.ndarray, b: np.ndarray) -> bool:
    """An edge normal of ``a`` or ``b`` separates the two convex polygons (separating axis theorem)."""
    for poly in (a, b):
        for k in range(len(poly)):
            edge = poly[(k + 1) % len(poly)] - poly[k]
            normal = np.array([-edge[1], edge[0]])
            pa, pb = a @ normal, b @ normal
            if pa.max() < pb.min() or pb.max() < pa.min():
                return True
    return False


def footprint_gap(a: np.ndarray, b: np.ndarray) -> float:
    """The horizontal gap between two footprints (corners from ``footprint_corners``), 0 where they
    touch or overlap: apart, the shortest distance from a corner of one to an edge of the other.
    Eight points each time, so plain numpy rather than a geometry library."""
    if not _separated(a, b):
        return 0.0
    return min(
        _point_segment_distance(p, q[k], q[(k + 1) % len(q)])
        for ps, q in ((a, b), (b, a))
        for p in ps
        for k in range(len(q))
    )
