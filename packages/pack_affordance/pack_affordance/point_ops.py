"""Point-cloud operations of PointNet++ in plain PyTorch: they run on CPU and GPU alike.

No custom CUDA extension to build. Batched tensors are (B, N, 3) for positions and (B, N, C) for
features; indices are int64 into the N axis. Farthest point sampling treats every point alike, so
points at (or near) the origin are sampled like any other (the common CUDA kernel skips points with
a norm under 1e-3). Neighbour searches are exact brute force, chunked so memory stays bounded.
"""

from __future__ import annotations

import numpy as np
import torch

# Query rows per chunk of a brute-force neighbour search (bounds memory at CHUNK x N distances).
CHUNK = 1024


def square_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise squared distances (B, P, Q) between a (B, P, 3) and b (B, Q, 3), clamped at zero."""
    d = (a * a).sum(-1, keepdim=True) + (b * b).sum(-1).unsqueeze(1) - 2 * a @ b.transpose(1, 2)
    return d.clamp_min_(0.0)


def _fps_numpy(xyz: np.ndarray, k: int, start: int) -> np.ndarray:
    # PyTorch's per-operation dispatch makes this sequential loop about 5x slower than numpy on CPU.
    xt = np.ascontiguousarray(xyz.T, dtype=np.float64)
    sq = (xt * xt).sum(0)
    dist = np.full(xyz.shape[0], np.inf)
    idx = np.empty(k, dtype=np.int64)
    far = start
    for i in range(k):
        idx[i] = far
        d = sq - 2.0 * (xt[:, far] @ xt) + sq[far]
        np.minimum(dist, d, out=dist)
        far = int(dist.argmax())
    return idx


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
    take = min(k, n)
    if xyz.device.type == "cpu":
        arr = xyz.detach().numpy()
        idx = torch.from_numpy(np.stack([_fps_numpy(arr[i], take, start) for i in range(len(arr))]))
    else:
        idx = _fps_torch(xyz.detach(), take, start)
    if take < k:
        idx = idx[:, torch.arange(k, device=idx.device) % take]
    return idx


def gather_points(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """values (B, N, C) picked at idx (B, ...) -> (B, ..., C)."""
    b = values.shape[0]
    flat = idx.reshape(b, -1)
    out = torch.gather(values, 1, flat.unsqueeze(-1).expand(-1, -1, values.shape[-1]))
    return out.reshape(*idx.shape, values.shape[-1])


def knn(query: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The k nearest of points (B, N, 3) to each query (B, Q, 3): squared distances and indices,
    both (B, Q, k), nearest first. k larger than N repeats the farthest neighbour."""
    n = points.shape[1]
    take = min(k, n)
    idxs = []
    for s in range(0, query.shape[1], CHUNK):
        d = square_distance(query[:, s : s + CHUNK], points)
        idxs.append(d.topk(take, dim=-1, largest=False, sorted=True)[1])
    idx = torch.cat(idxs, 1)
    # The expansion |a|^2 + |b|^2 - 2ab selects neighbours fast but loses precision for near points
    # (a point's distance to itself comes out ~1e-8, not 0); recompute the chosen ones directly.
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
    does not depend on the order of the points.
    """
    dist, idx = knn(centres, points, nsample)
    outside = dist > radius * radius
    return torch.where(outside, idx[..., :1].expand_as(idx), idx)


def three_nn_weights(query: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices (B, Q, 3) of each query's three nearest points and their inverse-distance weights
    (summing to one). No radius cut-off: a query far from everything still gets its three nearest."""
    dist, idx = knn(query, points, 3)
    recip = 1.0 / (dist.sqrt() + 1e-8)
    return idx, recip / recip.sum(-1, keepdim=True)


def interpolate(values: torch.Tensor, idx: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Weighted sum of values (B, N, C) at idx (B, ..., 3) with weights (B, ..., 3) -> (B, ..., C)."""
    return (gather_points(values, idx) * weights.unsqueeze(-1)).sum(-2)


def three_nn_interpolate(query: torch.Tensor, points: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """values (B, N, C) known at points (B, N, 3), interpolated at query (B, Q, 3) from the three
    nearest points with inverse-distance weights."""
    idx, w = three_nn_weights(query, points)
    return interpolate(values, idx, w)
