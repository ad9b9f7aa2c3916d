"""The kernel's scene read on a lattice: trilinear interpolation between lattice nodes, each node's
value the three-nearest-centre interpolation that O2O-Afford evaluates at every kernel point.

Dense inference places 128 kernel points around each of 512 query points: 65,536 positions per
yaw, whose exact three nearest first-level centres were the largest single cost of a prediction
(a KD-tree search three times the network's whole matrix-product floor). The kernel points of
neighbouring queries crowd into the same space, so on a lattice of a spacing near the centres'
(about 2 cm) only a few thousand nodes are touched: the neighbour search runs on those nodes, and
each position blends its eight corners with trilinear weights, index arithmetic and no search.
The value is still a fixed convex combination of centre rows (24 of them, weights summing to
one), linear in the features, so the first kernel layer can be applied to the centres first, as
before; a model trained with a lattice (`ModelConfig.kernel_lattice`) reads its scene this way
in training and in inference alike.

The lattice is anchored at the frame's origin (node i at i * spacing), so a node's value does not
depend on which positions asked for it: the same scene gives the same value at a point whatever
else is scored with it.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from pack_affordance.network.point_kernels import lattice_layout
from pack_affordance.network.point_ops import kernel_input, three_nn_weights, weighted_rows

# Corner offsets of a lattice cell, z fastest (the order of the corner weights below).
_CORNERS = torch.tensor([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=torch.long)
# Node tables cover the positions' whole bounding block up to this many lattice nodes (the corner
# indices are then plain arithmetic); a larger block (a cloud spread over metres) is indexed by
# its occupied nodes alone.
DENSE_NODES = 1 << 18


class LatticeRead(NamedTuple):
    """Where and how much each position reads: its 8 corner nodes, each node's 3 centres."""

    corner_idx: torch.Tensor  # (B, P, 8) rows of the node table
    corner_w: torch.Tensor  # (B, P, 8) trilinear weights, summing to one
    node_rows: torch.Tensor  # (N,) the table rows of the nodes a corner refers to
    node_idx: torch.Tensor  # (N, 3) rows of the flattened (B * L) centre table
    node_w: torch.Tensor  # (N, 3) inverse-distance weights, summing to one
    table_rows: int  # rows of the node table (rows no corner refers to stay zero)

    def nodes(self, values: torch.Tensor) -> torch.Tensor:
        """The node table (table_rows, C) of centre values (B, L, C) or (B * L, C)."""
        flat = values.reshape(-1, values.shape[-1])
        at_nodes = weighted_rows(flat, self.node_idx, self.node_w)
        if len(self.node_rows) == self.table_rows:
            return at_nodes
        return flat.new_zeros(self.table_rows, flat.shape[1]).index_copy(0, self.node_rows, at_nodes)

    def read(self, values: torch.Tensor) -> torch.Tensor:
        """Centre values (B, L, C) read at the positions: (B, P, C)."""
        b, p, n = self.corner_idx.shape
        flat = weighted_rows(
            self.nodes(values), self.corner_idx.reshape(b * p, n), self.corner_w.reshape(b * p, n)
        )
        return flat.reshape(b, p, -1)


def _trilinear(frac: torch.Tensor) -> torch.Tensor:
    """Corner weights (..., 8) in _CORNERS order from the position within the cell (..., 3)."""
    x, y, z = (torch.stack([1.0 - f, f], -1) for f in frac.unbind(-1))  # (..., 2) each
    return (x[..., :, None, None] * y[..., None, :, None] * z[..., None, None, :]).flatten(-3)


def _layout_torch(positions: torch.Tensor, spacing: float) -> tuple[torch.Tensor, ...]:
    """The lattice layout on any device: (corner rows, corner weights, used node rows, their
    scene, their positions, table row count); see point_kernels.lattice_layout for the fields."""
    b, p, _ = positions.shape
    device = positions.device
    scaled = positions.detach().double() / spacing
    base = scaled.floor()
    weight = _trilinear((scaled - base).to(positions.dtype))  # (B, P, 8)
    cell = base.long()
    low = cell.reshape(-1, 3).amin(0)
    extent = cell.reshape(-1, 3).amax(0) - low + 2  # the far corners too
    strides = torch.stack([extent[1] * extent[2], extent[2], torch.ones_like(extent[2])])
    per_scene = int(extent.prod())
    key = ((cell - low) * strides).sum(-1) + (torch.arange(b, device=device) * per_scene).view(b, 1)
    corner_key = key.unsqueeze(-1) + (_CORNERS.to(device) * strides).sum(-1)  # (B, P, 8)
    if b * per_scene <= DENSE_NODES:
        used = torch.zeros(b * per_scene, dtype=torch.bool, device=device)
        used[corner_key.reshape(-1)] = True
        node_rows = used.nonzero().squeeze(1)
        corner_idx, table_rows = corner_key, b * per_scene
    else:
        node_rows, inverse = torch.unique(corner_key.reshape(-1), return_inverse=True)
        corner_idx, table_rows = inverse.view(b, p, 8), len(node_rows)
    local = node_rows % per_scene
    node_cell = torch.stack([local // strides[0], (local // strides[1]) % extent[1], local % extent[2]], -1)
    node_xyz = ((node_cell + low).double() * spacing).to(positions.dtype)
    return corner_idx, weight, node_rows, node_rows // per_scene, node_xyz, table_rows


def lattice_read(positions: torch.Tensor, centres: torch.Tensor, spacing: float) -> LatticeRead:
    """How positions (B, P, 3) read values known at centres (B, L, 3) through a lattice of the
    given spacing (metres): see the module docstring. On CPU the layout is point_kernels'
    compiled loop (float32) or this module's torch code (any device, any dtype): the same values."""
    if not spacing > 0:
        raise ValueError(f"the lattice spacing must be positive, got {spacing}")
    b = positions.shape[0]
    device = positions.device
    if device.type == "cpu" and positions.dtype == torch.float32:
        arrays = lattice_layout(kernel_input(positions), float(spacing), DENSE_NODES)
        corner_idx, weight, node_rows, batch, node_xyz = (torch.from_numpy(a) for a in arrays[:5])
        table_rows = int(arrays[5])
    else:
        corner_idx, weight, node_rows, batch, node_xyz, table_rows = _layout_torch(positions, spacing)
    node_idx = torch.empty(len(node_rows), 3, dtype=torch.long, device=device)
    node_w = torch.empty(len(node_rows), 3, dtype=positions.dtype, device=device)
    n_centres = centres.shape[1]
    bounds = torch.searchsorted(batch, torch.arange(b + 1, device=device)).tolist()
    for i in range(b):  # each scene's nodes against its own centres (nodes are sorted by scene)
        lo, hi = bounds[i], bounds[i + 1]
        if hi > lo:
            idx, w = three_nn_weights(node_xyz[lo:hi].unsqueeze(0), centres[i : i + 1].detach())
            node_idx[lo:hi] = idx[0] + i * n_centres
            node_w[lo:hi] = w[0]
    return LatticeRead(corner_idx, weight, node_rows, node_idx, node_w, table_rows)
