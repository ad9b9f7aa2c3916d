"""PointNet++ layers (single-scale grouping) on channels-last tensors.

Set abstraction groups points around farthest-point centres and max-pools a shared MLP over each
group; feature propagation interpolates coarse features back to finer points (three nearest
neighbours) and mixes them with skip features. Both apply their first linear layer per point
*before* grouping or interpolating: grouping only copies rows and interpolation is a convex
combination, so this is the same function at a fraction of the cost (the layer runs on N points
instead of S x nsample groups, or on the coarse set instead of the fine one).
"""

from __future__ import annotations

import torch
from torch import nn

from pack_affordance.network.point_ops import (
    ball_query,
    farthest_point_sample,
    gather_points,
    interpolate,
    three_nn_weights,
)


class BatchNormLast(nn.BatchNorm1d):
    """BatchNorm over the last (channel) axis of a tensor of any rank.

    In eval mode without a graph it is the affine map x * scale + shift (one addcmul, kept until a
    parameter or statistic changes): the same function up to float rounding, at 2-13x less time
    than batch_norm's kernel on CPU (measured from 8 x 256 to 16384 x 64), where a prediction
    calls it some forty times.
    """

    _affine: tuple[tuple, torch.Tensor, torch.Tensor] | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training and not torch.is_grad_enabled():
            return torch.addcmul(*self._eval_affine(), x)
        shape = x.shape
        return super().forward(x.reshape(-1, shape[-1])).reshape(shape)

    def _eval_affine(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(shift, scale) of the running statistics, recomputed when any of them changes."""
        tensors = (self.weight, self.bias, self.running_mean, self.running_var)
        key = tuple((t.data_ptr(), t._version) for t in tensors) + (self.eps,)
        if self._affine is None or self._affine[0] != key:
            scale, shift = batch_norm_affine(self)
            self._affine = (key, shift, scale)
        return self._affine[1], self._affine[2]


def mlp_tail(widths: list[int]) -> nn.Sequential:
    """BN + ReLU after the (separately applied) first linear layer, then Linear-BN-ReLU blocks."""
    layers: list[nn.Module] = [BatchNormLast(widths[0]), nn.ReLU()]
    for a, b in zip(widths[:-1], widths[1:]):
        layers += [nn.Linear(a, b, bias=False), BatchNormLast(b), nn.ReLU()]
    return nn.Sequential(*layers)


def run_tail(tail: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """tail(x). In eval mode without a graph, with its batch norms folded into its linear layers
    (`folded_tail`, kept until a weight or statistic changes): each layer is one addmm and an
    in-place ReLU instead of three passes, the same function up to float rounding. While training
    without a graph, the ReLUs run in place (the same values, one allocation less per layer)."""
    if torch.is_grad_enabled():
        return tail(x)
    if not tail.training:
        (scale, shift), layers = cached_fold(tail)
        return run_folded(torch.addcmul(shift, x, scale).relu_(), layers)
    for layer in tail:
        x = x.relu_() if isinstance(layer, nn.ReLU) else layer(x)
    return x


def cached_fold(
    tail: nn.Sequential,
) -> tuple[tuple[torch.Tensor, torch.Tensor], list[tuple[torch.Tensor, torch.Tensor]]]:
    """folded_tail(tail), recomputed when a weight or statistic of the tail changes in place or
    moves (optimiser steps, load_state_dict, .to()): checked by each tensor's storage and version
    counter, a few microseconds where walking the module tree would take a hundred."""
    cached = tail.__dict__.get("_folded")
    if cached is not None and all(t.data_ptr() == ptr and t._version == v for t, ptr, v in cached[0]):
        return cached[1]
    tensors = [t for layer in tail for t in (*layer._parameters.values(), *layer._buffers.values())]
    state = [(t, t.data_ptr(), t._version) for t in tensors if t is not None]
    tail.__dict__["_folded"] = (state, folded_tail(tail))
    return tail.__dict__["_folded"][1]


def max_pool(x: torch.Tensor, dim: int) -> torch.Tensor:
    """The max over ``dim`` (PointNet's symmetric pooling), by the faster op for the case.

    While a graph is recorded, torch.max: its indices make the backward one scatter, about 3x
    faster than amax's (which compares every member with the maximum and counts ties); that is
    the largest tensor of a training step (the scene's first grouping). Otherwise amax, twice as
    fast without indices. The same values; the same gradients except where members tie exactly
    (amax splits the gradient among them, max gives it to one): in practice a ball query's padded
    duplicates, which are one input point, so its gradient sums to the same.
    """
    if torch.is_grad_enabled() and x.requires_grad:
        return x.max(dim).values
    return x.amax(dim)


def batch_norm_affine(bn: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """(scale, shift) with bn(x) == x * scale + shift in eval mode (running statistics)."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return scale, bn.bias - bn.running_mean * scale


def folded_tail(
    tail: nn.Sequential,
) -> tuple[tuple[torch.Tensor, torch.Tensor], list[tuple[torch.Tensor, torch.Tensor]]]:
    """An eval-mode mlp_tail with its batch norms folded: the first BN as (scale, shift) for the
    caller to fold into its first linear terms, then (weight, bias) per Linear-BN pair, so each
    layer is one addmm and an in-place ReLU (the same function up to float rounding)."""
    layers = list(tail)
    first = batch_norm_affine(layers[0])
    folded = []
    for i in range(2, len(layers), 3):
        scale, shift = batch_norm_affine(layers[i + 1])
        folded.append((layers[i].weight * scale[:, None], shift))
    return first, folded


def run_folded(x: torch.Tensor, layers: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    """The folded Linear-BN-ReLU layers on x (..., C), whose first BN and ReLU are already applied."""
    shape = x.shape[:-1]
    h = x.reshape(-1, x.shape[-1])
    for weight, bias in layers:
        h = torch.addmm(bias, h, weight.T).relu_()
    return h.reshape(*shape, h.shape[-1])


class SetAbstraction(nn.Module):
    """npoint centres by FPS; around each, up to nsample points within radius; shared MLP; max pool.

    The MLP sees each member's offset from its centre and its features, as in PointNet++.
    """

    def __init__(self, npoint: int, radius: float, nsample: int, in_channels: int, widths: list[int]):
        super().__init__()
        self.npoint, self.radius, self.nsample = npoint, radius, nsample
        self.first_xyz = nn.Linear(3, widths[0], bias=False)
        self.first_feat = nn.Linear(in_channels, widths[0], bias=False)
        self.tail = mlp_tail(widths)
        self.out_channels = widths[-1]

    def forward(
        self, xyz: torch.Tensor, feats: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """xyz (B, N, 3), feats (B, N, C) -> centres (B, S, 3), features (B, S, C'), centre indices."""
        centre_idx = farthest_point_sample(xyz, self.npoint)
        centres = gather_points(xyz, centre_idx)
        group = ball_query(centres, xyz, self.radius, self.nsample)
        per_point = self.first_xyz(xyz) + self.first_feat(feats)
        h = gather_points(per_point, group) - self.first_xyz(centres).unsqueeze(2)
        return centres, max_pool(run_tail(self.tail, h), 2), centre_idx


class GlobalSetAbstraction(nn.Module):
    """One group holding every point (offsets from the origin, the item's bottom centre)."""

    def __init__(self, in_channels: int, widths: list[int]):
        super().__init__()
        self.first_xyz = nn.Linear(3, widths[0], bias=False)
        self.first_feat = nn.Linear(in_channels, widths[0], bias=False)
        self.tail = mlp_tail(widths)
        self.out_channels = widths[-1]

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
        """(B, N, 3), (B, N, C) -> (B, C')."""
        return max_pool(run_tail(self.tail, self.first_xyz(xyz) + self.first_feat(feats)), 1)


class FeaturePropagation(nn.Module):
    """Coarse features interpolated at fine points, concatenated with the fine skip features, MLP."""

    def __init__(self, coarse_channels: int, skip_channels: int, widths: list[int]):
        super().__init__()
        self.first_coarse = nn.Linear(coarse_channels, widths[0], bias=False)
        self.first_skip = nn.Linear(skip_channels, widths[0], bias=False) if skip_channels else None
        self.tail = mlp_tail(widths)
        self.out_channels = widths[-1]

    def forward(
        self,
        fine_xyz: torch.Tensor,
        coarse_xyz: torch.Tensor,
        coarse_feats: torch.Tensor,
        skip: torch.Tensor | None,
    ) -> torch.Tensor:
        """Features (B, F, C') at fine_xyz (B, F, 3)."""
        if coarse_xyz.shape[1] == 1:  # a global feature: every fine point gets it
            h = self.first_coarse(coarse_feats).expand(-1, fine_xyz.shape[1], -1)
        else:
            idx, w = three_nn_weights(fine_xyz, coarse_xyz)
            h = interpolate(self.first_coarse(coarse_feats), idx, w)
        if self.first_skip is not None and skip is not None:
            h = h + self.first_skip(skip)
        return run_tail(self.tail, h)
