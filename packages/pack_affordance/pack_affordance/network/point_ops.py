"""Point-cloud operations of PointNet++ in plain PyTorch (compiled loops on CPU): exact, on any device.

No custom CUDA extension to build. Batched tensors are (B, N, 3) for positions and (B, N, C) for
features; indices are int64 into the N axis. Farthest point sampling treats every point alike, so
points at (or near) the origin are sampled like any other (the common CUDA kernel skips points with
a norm under 1e-3).

Neighbour searches are exact and have one definition on every path: neighbours in order of the
distance sqrt((dx^2 + dy^2) + dz^2) computed in float64 from the float32 coordinates, ties to
the lower index. Ties are common: a camera cloud is a pixel grid on planes, so mirror-image points
are exactly as far from a query (the old |a|^2 + |b|^2 - 2ab ranking in float32 broke them, and
near-ties up to 1e-5 relative, by rounding noise). On CPU every search and every farthest point
sample runs in pack_affordance.network.point_kernels (compiled, bucketed loops, bit for bit the same
answers; their inputs must be finite); on a GPU they are chunked brute force with a stable sort and
a torch loop. Returned distances are float32, computed from the chosen points as torch computes
them (by torch where a gradient may flow from them).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from pack_affordance.network.point_kernels import (
    FPS_POINTS_PER_BUCKET,
    ball_groups,
    farthest_point_order,
    knn_points_per_cell,
    nearest_neighbours,
    squared_distances,
)

# Query rows per chunk of a brute-force neighbour search (memory is bounded at CHUNK x N too).
CHUNK = 1024


def kernel_input(points: torch.Tensor, dtype: torch.dtype | None = None) -> np.ndarray:
    """The numpy array point_kernels reads (optionally cast): finite coordinates only, since the
    compiled loops do not check their indices and a NaN would bucket a point outside the grid."""
    arr = points.detach().to(dtype or points.dtype).numpy()
    if not np.isfinite(arr).all():
        raise ValueError(f"point coordinates must be finite: {int((~np.isfinite(arr)).sum())} are not")
    return arr


def square_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise squared distances (B, P, Q) between a (B, P, 3) and b (B, Q, 3), clamped at zero.

    The fast |a|^2 + |b|^2 - 2ab expansion (one matrix product): for bulk distances, not rankings.
    """
    d = (a * a).sum(-1, keepdim=True) + (b * b).sum(-1).unsqueeze(1) - 2 * a @ b.transpose(1, 2)
    return d.clamp_min_(0.0)


# --- farthest point sampling -----------------------------------------------------------------


def _fps_torch(xyz: torch.Tensor, k: int, start: int) -> torch.Tensor:
    b, n, _ = xyz.shape
    rows = torch.arange(b, device=xyz.device)
    dist = torch.full((b, n), float("inf"), device=xyz.device, dtype=xyz.dtype)
    idx = torch.empty(b, k, dtype=torch.long, device=xyz.device)
    far = torch.full((b,), start, dtype=torch.long, device=xyz.device)
    for i in range(k):
        idx[:, i] = far
        d = ((xyz - xyz[rows, far].unsqueeze(1)) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        far = dist.argmax(1)
    return idx


def farthest_point_sample(xyz: torch.Tensor, k: int, start: int = 0) -> torch.Tensor:
    """Indices (B, k) of k points picked greedily, each farthest from those already picked.

    Starts at index `start` (the first point by default, so the result is deterministic; shuffle
    the cloud for a random start). Any prefix of the result is itself a farthest point sample.
    k larger than N repeats the sample cyclically.
    """
    if xyz.dim() != 3 or xyz.shape[-1] != 3:
        raise ValueError(f"xyz must be (B, N, 3), got {tuple(xyz.shape)}")
    n = xyz.shape[1]
    if n == 0 or k < 1:
        raise ValueError(f"need at least one point and k >= 1 (N={n}, k={k})")
    if not 0 <= start < n:
        raise ValueError(f"start must index one of the N={n} points, got {start}")
    take = min(k, n)
    if xyz.device.type == "cpu":
        arr = kernel_input(xyz)
        idx = torch.from_numpy(
            np.stack([farthest_point_order(c, take, start, FPS_POINTS_PER_BUCKET) for c in arr])
        )
    else:
        idx = _fps_torch(xyz.detach(), take, start)
    if take < k:
        idx = idx[:, torch.arange(k, device=idx.device) % take]
    return idx


# --- gathers and interpolation ---------------------------------------------------------------


def _flat_index(idx: torch.Tensor, n: int) -> torch.Tensor:
    """idx (B, ...) into N -> (B * prod(...),) into the (B * N) rows of a flattened batch."""
    b = idx.shape[0]
    flat = idx.reshape(b, -1)
    if b > 1:
        flat = flat + (torch.arange(b, device=idx.device) * n).unsqueeze(1)
    return flat.reshape(-1)


def gather_points(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """values (B, N, C) picked at idx (B, ...) -> (B, ..., C) (one index_select over the batch)."""
    b, n, c = values.shape
    out = values.reshape(b * n, c).index_select(0, _flat_index(idx, n))
    return out.reshape(*idx.shape, c)


def weighted_rows(table: torch.Tensor, idx: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Weighted sums of rows of table (R, C): row idx (M, n) times weights (M, n), summed -> (M, C).

    One embedding_bag (sum, per-sample weights): no (M, n, C) intermediate, 30x faster than a
    gather and a weighted sum on CPU. Falls back to the gather while gradients are recorded, so
    training keeps the autograd graph it was developed with.
    """
    if torch.is_grad_enabled() and (table.requires_grad or weights.requires_grad):
        return (table.index_select(0, idx.reshape(-1)).view(*idx.shape, -1) * weights.unsqueeze(-1)).sum(-2)
    return F.embedding_bag(idx, table, per_sample_weights=weights.to(table.dtype), mode="sum")


def interpolate(values: torch.Tensor, idx: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Weighted sum of values (B, N, C) at idx (B, ..., 3) with weights (B, ..., 3) -> (B, ..., C)."""
    b, n, c = values.shape
    nn = idx.shape[-1]
    out = weighted_rows(
        values.reshape(b * n, c), _flat_index(idx, n).reshape(-1, nn), weights.reshape(-1, nn)
    )
    return out.reshape(*idx.shape[:-1], c)


# --- neighbour searches ----------------------------------------------------------------------


def _sorted_rows(d: torch.Tensor, k: int) -> torch.Tensor:
    """Column indices of the k smallest of each row of d, in (value, column) order."""
    return torch.sort(d, dim=-1, stable=True)[1][..., :k]


def _canonical_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """sqrt((dx^2 + dy^2) + dz^2) in float64 between broadcastable (..., 3) tensors: the distance
    every search ranks by (scipy's KD-tree computes exactly this)."""
    diff = a.double() - b.double()
    dx, dy, dz = diff.unbind(-1)
    return ((dx * dx + dy * dy) + dz * dz).sqrt()


def _knn_brute(query: torch.Tensor, points: torch.Tensor, k: int) -> torch.Tensor:
    """Exact k nearest by brute force, chunked: (B, Q, k) indices."""
    n = points.shape[1]
    rows = max(1, min(CHUNK, (1 << 20) // max(n, 1)))
    out = [
        _sorted_rows(_canonical_distance(query[:, s : s + rows, None, :], points[:, None]), k)
        for s in range(0, query.shape[1], rows)
    ]
    return torch.cat(out, 1)


def knn_indices(query: torch.Tensor, points: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (B, Q, k) of the k nearest of points (B, N, 3) to each query (B, Q, 3), nearest first
    (exact; ties to the lower index); k at most N."""
    b, n = query.shape[0], points.shape[1]
    if not 1 <= k <= n:
        raise ValueError(f"k must be in [1, N={n}], got {k}")
    if query.device.type != "cpu":
        return _knn_brute(query.detach(), points.detach(), k)
    qa, pa = kernel_input(query, torch.float32), kernel_input(points, torch.float32)
    return torch.from_numpy(
        np.stack([nearest_neighbours(qa[i], pa[i], k, knn_points_per_cell(k)) for i in range(b)])
    )


def _plain_float32_cpu(*tensors: torch.Tensor) -> bool:
    """Whether point_kernels can stand in for torch: float32 CPU tensors no gradient flows from."""
    grad = torch.is_grad_enabled()
    return all(
        t.device.type == "cpu" and t.dtype == torch.float32 and not (grad and t.requires_grad)
        for t in tensors
    )


def knn(query: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The k nearest of points (B, N, 3) to each query (B, Q, 3): squared distances and indices,
    both (B, Q, k), nearest first. k larger than N repeats the farthest neighbour."""
    n = points.shape[1]
    take = min(k, n)
    idx = knn_indices(query, points, take)
    if _plain_float32_cpu(query, points):  # the same float32 values, without torch's passes
        q, p, i = query.detach().numpy(), points.detach().numpy(), idx.numpy()
        dist = torch.from_numpy(np.stack([squared_distances(q[j], p[j], i[j]) for j in range(len(i))]))
    else:
        dist = ((gather_points(points, idx) - query.unsqueeze(2)) ** 2).sum(-1)
    if take < k:
        pad = k - take
        dist = torch.cat([dist, dist[..., -1:].expand(*dist.shape[:-1], pad)], -1)
        idx = torch.cat([idx, idx[..., -1:].expand(*idx.shape[:-1], pad)], -1)
    return dist, idx


def ball_query(centres: torch.Tensor, points: torch.Tensor, radius: float, nsample: int) -> torch.Tensor:
    """Groups (B, S, nsample) of point indices within `radius` of each centre.

    The nearest nsample points inside the ball, nearest first; a ball holding fewer points is
    padded with its nearest point (the PointNet++ convention of repeating a member), so the result
    does not depend on the order of the points. Float32 clouds on CPU take point_kernels'
    ball_groups, which searches no farther than the radius (the same groups, tested).
    """
    if _plain_float32_cpu(centres, points) and nsample <= points.shape[1]:
        c, p = kernel_input(centres), kernel_input(points)
        per_cell = knn_points_per_cell(nsample)
        groups = [ball_groups(c[i], p[i], radius, nsample, per_cell) for i in range(len(c))]
        return torch.from_numpy(np.stack(groups))
    dist, idx = knn(centres, points, nsample)
    outside = dist > radius * radius
    return torch.where(outside, idx[..., :1].expand_as(idx), idx)


def inverse_distance_weights(dist: torch.Tensor) -> torch.Tensor:
    """Weights (..., k) summing to one from squared distances (..., k): 1 / distance, normalised."""
    recip = 1.0 / (dist.sqrt() + 1e-8)
    return recip / recip.sum(-1, keepdim=True)


def three_nn_weights(query: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices (B, Q, 3) of each query's three nearest points and their inverse-distance weights
    (summing to one). No radius cut-off: a query far from everything still gets its three nearest."""
    dist, idx = knn(query, points, 3)
    return idx, inverse_distance_weights(dist)


def three_nn_interpolate(query: torch.Tensor, points: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """values (B, N, C) known at points (B, N, 3), interpolated at query (B, Q, 3) from the three
    nearest points with inverse-distance weights."""
    idx, w = three_nn_weights(query, points)
    return interpolate(values, idx, w)
