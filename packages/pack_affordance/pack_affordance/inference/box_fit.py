"""Which placements the box allows: the item's footprint inside the inner walls.

The scene cloud is cropped to the inside of the walls, so the network never sees a wall: next to
one, its score cannot tell whether the item's far side would land on the rim. It often could not:
of the developed model's 99 unstable placements over the 600 rates scenes (model trained on
data/variety_v2), 89 were aimed with the footprint past a wall. The packer knows the box
(``BoxSpec``) and has the complete item cloud, so it rules those out exactly, by geometry alone
(no rule, no simulation): the same for every model.

The footprint keeps ``defaults.WALL_MARGIN`` from the walls: the item cloud's extent falls short of the
item's own by up to the gap between its points, and an item aimed flush against a wall by that
estimate reached over it (the simulator, like a real box, holds the true footprint; it is
dropped onto the rim). A gripper needs that clearance anyway.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

import numpy as np
import torch

from pack_msgs_py.box import BoxSpec

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)

BOX_TURNS = (1, 2, 4)
"""Turns of the box onto itself that inference averages over and training draws (1 = none): the box
frame's origin is the centre of the inner floor, so every box maps onto itself by a half turn
about z, and a square one by a quarter turn; the camera above the centre sees the turned contents
as it sees them (the pixel grid turns with them)."""


def quarter_turn(xyz: ArrayT, quarters: int) -> ArrayT:
    """Points (..., 3) (numpy or torch) turned about z by quarters x 90 degrees, counterclockwise:
    exact (negations and swaps only), so a turned cloud's distances are the very same floats."""
    x, y = xyz[..., 0], xyz[..., 1]
    out = xyz.copy() if isinstance(xyz, np.ndarray) else xyz.clone()
    out[..., 0], out[..., 1] = ((x, y), (-y, x), (-x, -y), (y, -x))[quarters % 4]
    return out


def check_box_turns(turns: int, box: BoxSpec | None = None) -> None:
    """ValueError unless `turns` is one of BOX_TURNS (and, for 4, the box is square)."""
    if turns not in BOX_TURNS:
        raise ValueError(f"box_turns must be one of {BOX_TURNS}, got {turns!r}")
    if box is not None and turns == 4 and box.inner_x != box.inner_y:
        raise ValueError(
            f"box_turns 4 needs a square box, this one is {box.inner_x:.3f} x {box.inner_y:.3f} m"
            " (use 2: every box has the half turn)"
        )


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
