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


def does_not_fit(box: BoxSpec, size: Sequence[float]) -> str | None:
    """Why an item of ``size`` (x, y, z, m) cannot go into the empty box in any yaw, or None: its
    footprint wider than the floor, or its height past the rim by more than RIM_TOLERANCE."""
    short, long = sorted(float(v) for v in size[:2])
    floor_short, floor_long = sorted((box.inner_x, box.inner_y))
    dims = " x ".join(f"{float(v):.3g}" for v in size[:3])
    inner = f"{box.inner_x:.3g} x {box.inner_y:.3g} x {box.inner_z:.3g} m inside"
    if short > floor_short or long > floor_long:
        return f"its footprint ({dims} m) is larger than the box's floor ({inner})"
    if float(size[2]) > box.inner_z + RIM_TOLERANCE:
        return f"it is {float(size[2]):.3g} m tall, more than the box holds ({inner})"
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


_NEXT = [1, 2, 3, 0]  # each footprint corner's successor: its edges run corner to successor


def _separated(a: np.ndarray, b: np.ndarray) -> bool:
    """An edge normal of ``a`` or ``b`` separates the two convex polygons (separating axis theorem)."""
    edges = np.concatenate([a[_NEXT] - a, b[_NEXT] - b])
    normals = np.stack([-edges[:, 1], edges[:, 0]], 1).T  # (2, 8)
    pa, pb = a @ normals, b @ normals
    return bool(((pa.max(0) < pb.min(0)) | (pb.max(0) < pa.min(0))).any())


def footprint_gap(a: np.ndarray, b: np.ndarray) -> float:
    """The horizontal gap between two footprints (corners from ``footprint_corners``), 0 where they
    touch or overlap: apart, the shortest distance from a corner of one to an edge of the other.
    Eight points against eight edges, so plain numpy (all 32 distances at once) rather than a
    geometry library."""
    if not _separated(a, b):
        return 0.0
    best = np.inf
    for points, poly in ((a, b), (b, a)):
        start, edge = poly, poly[_NEXT] - poly  # (4, 2) each
        rel = points[:, None, :] - start[None]  # (4 points, 4 edges, 2)
        t = np.clip((rel * edge).sum(-1) / np.maximum((edge * edge).sum(-1), 1e-18), 0.0, 1.0)
        best = min(best, float(np.sqrt(((rel - t[..., None] * edge) ** 2).sum(-1)).min()))
    return best
