"""Point-cloud operations of PointNet++ in plain PyTorch (plus scipy/Open3D on CPU): exact, on any device.

No custom CUDA extension to build. Batched tensors are (B, N, 3) for positions and (B, N, C) for
features; indices are int64 into the N axis. Farthest point sampling treats every point alike, so
points at (or near) the origin are sampled like any other (the common CUDA kernel skips points with
a norm under 1e-3).

Neighbour searches are exact and have one definition on every path: neighbours in order of the
distance sqrt((dx^2 + dy^2) + dz^2) computed in float64 from the float32 coordinates, ties to
the lower index. Ties are common: a camera cloud is a pixel grid on planes, so mirror-image points
are exactly as far from a query (the old |a|^2 + |b|^2 - 2ab ranking in float32 broke them, and
near-ties up to 1e-5 relative, by rounding noise). On CPU the large searches run on a scipy
KD-tree (the dense head's 65,536 kernel positions against 512 centres: under a tenth of the
brute-force time): its order is kept, ties it returned are put in index order, and a row where a
point it left out could tie with the last one kept is redone from all points in that ball. Small
searches, and every search on a GPU, are chunked brute force with a stable sort. Returned
distances are float32, recomputed from the chosen points as before (so they carry gradients like
any other op).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

# Query rows per chunk of a brute-force neighbour search (memory is bounded at CHUNK x N too).
CHUNK = 1024
# CPU searches with query x point count at or above this use the KD-tree.
KDTREE_MIN_WORK = 1 << 15
# KD-tree queries run on torch's thread count from this many query points, on one thread below:
# a second scipy worker thread is slower there than none, as torch's own threads still hold the
# cores (dense inference 157 -> 140 ms on two cores with one worker for every search; measured).
KDTREE_PARALLEL_QUERIES = 20000
# CPU farthest point sampling uses Open3D's loop (then orders its picks) from this many points.
OPEN3D_FPS_MIN_POINTS = 1024
# Relative margin under which the next KD-tree candidate counts as a possible tie (float64 rounding).
_TIE_MARGIN = 1e-9


def square_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise squared distances (B, P, Q) between a (B, P, 3) and b (B, Q, 3), clamped at zero.

    The fast |a|^2 + |b|^2 - 2ab expansion (one matrix product): for bulk distances, not rankings.
    """
    d = (a * a).sum(-1, keepdim=True) + (b * b).sum(-1).unsqueeze(1) - 2 * a @ b.transpose(1, 2)
    return d.clamp_min_(0.0)


# --- farthest point sampling -----------------------------------------------------------------


def _fps_numpy(xyz: np.ndarray, k: int, start: int) -> np.ndarray:
    # PyTorch's per-operation dispatch makes this sequential loop about 5x slower than numpy on CPU.
    # Distances as Open3D's loop computes them, so both paths pick alike.
    x, y, z = (np.ascontiguousarray(xyz[:, i], dtype=np.float64) for i in range(3))
    dist = np.full(xyz.shape[0], np.inf)
    idx = np.empty(k, dtype=np.int64)
    far = start
    for i in range(k):
        idx[i] = far
        dx, dy, dz = x - x[far], y - y[far], z - z[far]
        np.minimum(dist, (dx * dx + dy * dy) + dz * dz, out=dist)
        far = int(dist.argmax())
    return idx


def _fps_open3d(xyz: np.ndarray, k: int, start: int) -> np.ndarray | None:
    """Open3D's C++ loop picks the same set as _fps_numpy (farthest point, first index on ties) in
    a third of the time, but returns it in index order; FPS on the picked set alone restores the
    pick order (the next pick is the farthest of all points, so also of the picked ones). None when
    Open3D is missing or the cloud has fewer than k distinct points (Open3D then repeats a pick)."""
    try:
        import open3d as o3d
    except ImportError:  # pragma: no cover - open3d is pinned in requirements.txt
        return None
    n = xyz.shape[0]
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz, np.float64)))
    tag = np.zeros((n, 3))
    tag[:, 0] = np.arange(n)
    pc.normals = o3d.utility.Vector3dVector(tag)
    picked = np.asarray(pc.farthest_point_down_sample(k, start).normals)[:, 0].astype(np.int64)
    if len(picked) != k:
        return None
    return picked[_fps_numpy(xyz[picked], k, int(np.searchsorted(picked, start)))]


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


def _fps_cpu(xyz: np.ndarray, k: int, start: int) -> np.ndarray:
    if k < xyz.shape[0] and xyz.shape[0] >= OPEN3D_FPS_MIN_POINTS:
        picked = _fps_open3d(xyz, k, start)
        if picked is not None:
            return picked
    return _fps_numpy(xyz, k, start)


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
        idx = torch.from_numpy(np.stack([_fps_cpu(arr[i], take, start) for i in range(len(arr))]))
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


def _knn_kdtree(query: np.ndarray, points: np.ndarray, k: int, workers: int) -> np.ndarray:
    """Exact k nearest (Q, k) via a KD-tree on one cloud; float32 (Q, 3) and (N, 3) inputs."""
    from scipy.spatial import cKDTree

    n = points.shape[0]
    fetch = min(k + 1, n)
    q64, p64 = query.astype(np.float64), points.astype(np.float64)
    tree = cKDTree(p64)
    # The tree's distances are sqrt((dx^2 + dy^2) + dz^2) in float64, the brute-force path's too.
    dist, cand = tree.query(q64, k=fetch, workers=workers)
    dist, cand = dist.reshape(len(query), fetch), cand.reshape(len(query), fetch)
    # A point the tree left out may tie with the last one kept (camera clouds are pixel grids
    # on planes: mirror-image points are exactly as far); those rows are redone from a ball.
    tied = np.flatnonzero(dist[:, k] <= dist[:, k - 1] * (1.0 + _TIE_MARGIN)) if fetch > k else []
    dist, cand = dist[:, :k], cand[:, :k]
    # Ties the tree kept go by index.
    swapped = np.flatnonzero(((dist[:, 1:] == dist[:, :-1]) & (cand[:, 1:] < cand[:, :-1])).any(1))
    if len(swapped):
        order = np.lexsort((cand[swapped], dist[swapped]), axis=-1)
        cand[swapped] = np.take_along_axis(cand[swapped], order, 1)
    if len(tied):
        balls = tree.query_ball_point(q64[tied], dist[tied, k - 1] * (1.0 + 2 * _TIE_MARGIN))
        for row, members in zip(tied, balls):
            members = np.asarray(members, dtype=np.int64)
            diff = p64[members] - q64[row]
            d = np.sqrt((diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1]) + diff[:, 2] * diff[:, 2])
            cand[row] = members[np.lexsort((members, d))[:k]]
    return np.ascontiguousarray(cand)


def knn_indices(query: torch.Tensor, points: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (B, Q, k) of the k nearest of points (B, N, 3) to each query (B, Q, 3), nearest first
    (exact; ties to the lower index); k at most N."""
    b, q = query.shape[:2]
    n = points.shape[1]
    if not 1 <= k <= n:
        raise ValueError(f"k must be in [1, N={n}], got {k}")
    if query.device.type != "cpu" or q * n < KDTREE_MIN_WORK or k == n:
        return _knn_brute(query.detach(), points.detach(), k)
    qa, pa = query.detach().float().numpy(), points.detach().float().numpy()
    workers = max(1, torch.get_num_threads()) if q >= KDTREE_PARALLEL_QUERIES else 1
    return torch.from_numpy(np.stack([_knn_kdtree(qa[i], pa[i], k, workers) for i in range(b)]))


def knn(query: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The k nearest of points (B, N, 3) to each query (B, Q, 3): squared distances and indices,
    both (B, Q, k), nearest first. k larger than N repeats the farthest neighbour."""
    n = points.shape[1]
    take = min(k, n)
    idx = knn_indices(query, points, take)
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
