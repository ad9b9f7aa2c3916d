"""Which placements the box allows: the item's footprint inside the inner walls.

The scene cloud is cropped to the inside of the walls, so the network never sees a wall: next to
one, its score cannot tell whether the item's far side would land on the rim. It often could not:
of the developed model's 99 unstable placements over the 600 rates scenes (model trained on
data/variety_v2), 89 were aimed with the footprint past a wall. The packer knows the box
(``BoxSpec``) and has the complete item cloud, so it rules those out exactly, by geometry alone
(no rule, no simulation): the same for every model.

The footprint keeps ``WALL_MARGIN`` from the walls: the item cloud's extent falls short of the
item's own by up to the gap between its points, and an item aimed flush against a wall by that
estimate reached over it (the simulator, like a real box, holds the true footprint; it is
dropped onto the rim). A gripper needs that clearance anyway.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pack_msgs_py.box import BoxSpec

WALL_MARGIN = 0.005
"""m the footprint keeps inside the inner walls when the packer rules placements out: the wall's
thickness. Of the shipped model's 11 unstable placements over the 200 in-distribution rates
scenes, 2 were aimed within 1 mm of a wall by the cloud's extent and past it by the item's."""

TOUCHING = 1e-6
"""m: a footprint this far past a wall still touches it (float32 clouds round by about that much)."""


def footprint_extent(item_xyz: np.ndarray, yaw: float) -> tuple[float, float, float, float]:
    """(min x, max x, min y, max y) of the item cloud (item frame, origin at its bottom centre)
    turned about z by ``yaw``, as the model and the simulator turn it."""
    c, s = np.cos(yaw), np.sin(yaw)
    x = c * item_xyz[:, 0] - s * item_xyz[:, 1]
    y = s * item_xyz[:, 0] + c * item_xyz[:, 1]
    return float(x.min()), float(x.max()), float(y.min()), float(y.max())


def inside_walls(
    scene_xyz: np.ndarray, item_xyz: np.ndarray, yaws: Sequence[float], box: BoxSpec, margin: float = 0.0
) -> np.ndarray:
    """(Y, n) bool: with its bottom centre at scene point j and turned by yaw i, the item's
    footprint stays within ``margin`` inside the inner walls in x and y."""
    xy = np.asarray(scene_xyz, np.float64)[:, :2]
    item = np.asarray(item_xyz, np.float64)
    out = np.empty((len(yaws), len(xy)), bool)
    hx, hy = box.half_x - margin + TOUCHING, box.half_y - margin + TOUCHING
    for i, yaw in enumerate(yaws):
        x0, x1, y0, y1 = footprint_extent(item, float(yaw))
        in_x = (xy[:, 0] + x0 >= -hx) & (xy[:, 0] + x1 <= hx)
        out[i] = in_x & (xy[:, 1] + y0 >= -hy) & (xy[:, 1] + y1 <= hy)
    return out
