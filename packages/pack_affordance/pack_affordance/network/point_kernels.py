"""Compiled CPU loops of the point operations (numba), by spatial bucketing: farthest point
sampling, exact k-nearest neighbours, ball-query groups and their squared distances on one cloud,
and the kernel lattice's layout (pack_affordance.network.lattice).

Why our own loops: PointNet++ on CPU spends most of its time outside matrix products, in these
searches; the field's libraries either return FPS picks in index order (Open3D, whose order then
cost a second loop) or answer small k-NN queries with microseconds of per-query overhead (scipy's
KD-tree: 8.4 ms for the 10,000 scene points against 512 queries, 2.4 ms here). numba compiles the
loops once and caches them next to this file (or, where that is read-only, in numba's user-wide
cache, NUMBA_CACHE_DIR to choose). They do not check their indices: callers pass finite
coordinates (point_ops.kernel_input checks).

All are exact to the definitions in pack_affordance.network.point_ops, bit for bit: every distance is
((dx^2 + dy^2) + dz^2) in float64 from the float32 coordinates, in that order (no fast-math, no
fused multiply-add); FPS takes the first index among equally far points; k-NN ranks by
(sqrt(distance^2), index). Buckets only skip work that provably cannot change the answer (a box
bound computed with the same monotone roundings), so the picks do not depend on the bucketing.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Points per bucket of the FPS grid (measured: 64-256 within 20 % on a 10,000-point camera cloud).
FPS_POINTS_PER_BUCKET = 64
# Points per k-NN grid cell on average (measured on a prediction's own searches with 1-6 points a
# cell, since the grid is built by a counting sort: 2 is the fastest for k = 3, 4 for the ball
# queries' k = 32; 4 costs the 3-NN searches 10-30 % more).
KNN_POINTS_PER_CELL = 4
SMALL_K_POINTS_PER_CELL = 2
SMALL_K = 4


def knn_points_per_cell(k: int) -> int:
    """The k-NN grid's points per cell for k neighbours."""
    return SMALL_K_POINTS_PER_CELL if k <= SMALL_K else KNN_POINTS_PER_CELL


# Relative slack on a squared distance bound so that a point whose rounded distance ties the k-th
# (sqrt rounds several squared distances to one value) is still compared exactly.
_TIE_SLACK = 1e-15


@njit(cache=True, nogil=True)
def _grid_order(x: np.ndarray, y: np.ndarray, cell_size_x: float, cell_size_y: float, gx: int, gy: int):
    """Points bucketed on a gx x gy grid over (x, y) from the minimum corner: the point order
    (bucket by bucket, index order within one) and each bucket's start in it."""
    n = x.shape[0]
    lx, ly = x.min(), y.min()
    cell = np.empty(n, np.int64)
    for j in range(n):
        cx = min(int((x[j] - lx) / cell_size_x), gx - 1)
        cy = min(int((y[j] - ly) / cell_size_y), gy - 1)
        cell[j] = cx * gy + cy
    start = np.zeros(gx * gy + 1, np.int64)
    for j in range(n):
        start[cell[j] + 1] += 1
    for c in range(gx * gy):
        start[c + 1] += start[c]
    # A counting sort, stable (index order within a bucket) like argsort(kind="mergesort") of
    # `cell`, in linear time: 0.11 ms for 10,000 points where the sort took 0.74.
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for j in range(n):
        order[fill[cell[j]]] = j
        fill[cell[j]] += 1
    return order, start


@njit(cache=True, nogil=True)
def farthest_point_order(xyz: np.ndarray, k: int, start: int, per_bucket: int) -> np.ndarray:
    """k indices into xyz (N, 3), k <= N, picked greedily, each farthest (squared distance to the
    picked set) from those picked before, first index on ties, starting at `start`.

    Buckets keep their farthest point; a new pick updates only the buckets whose box is nearer to
    it than their farthest point's distance (elsewhere no distance can shrink), so late picks touch
    a few buckets instead of all N points.
    """
    n = xyz.shape[0]
    x0 = xyz[:, 0].astype(np.float64)
    y0 = xyz[:, 1].astype(np.float64)
    z0 = xyz[:, 2].astype(np.float64)
    g = max(1, int(np.sqrt(n / per_bucket)))
    wx = max((x0.max() - x0.min()) / g, 1e-30)
    wy = max((y0.max() - y0.min()) / g, 1e-30)
    order, bstart = _grid_order(x0, y0, wx, wy, g, g)
    nb = g * g
    x, y, z = x0[order], y0[order], z0[order]
    lo = np.full((nb, 3), np.inf)
    hi = np.full((nb, 3), -np.inf)
    for b in range(nb):
        for j in range(bstart[b], bstart[b + 1]):
            lo[b, 0], hi[b, 0] = min(lo[b, 0], x[j]), max(hi[b, 0], x[j])
            lo[b, 1], hi[b, 1] = min(lo[b, 1], y[j]), max(hi[b, 1], y[j])
            lo[b, 2], hi[b, 2] = min(lo[b, 2], z[j]), max(hi[b, 2], z[j])
    dist = np.full(n, np.inf)
    far_dist = np.full(nb, np.inf)  # each bucket's largest distance and its point (original index)
    far_idx = np.full(nb, n, np.int64)
    for b in range(nb):
        if bstart[b + 1] == bstart[b]:
            far_dist[b] = -1.0
    picks = np.empty(k, np.int64)
    pick = start
    for i in range(k):
        picks[i] = pick
        cx, cy, cz = x0[pick], y0[pick], z0[pick]
        for b in range(nb):
            if bstart[b + 1] == bstart[b]:
                continue
            ex = max(lo[b, 0] - cx, 0.0, cx - hi[b, 0])
            ey = max(lo[b, 1] - cy, 0.0, cy - hi[b, 1])
            ez = max(lo[b, 2] - cz, 0.0, cz - hi[b, 2])
            if (ex * ex + ey * ey) + ez * ez >= far_dist[b]:
                continue  # no point of the bucket is nearer to the pick than to the picked set
            best, arg = -1.0, n
            for j in range(bstart[b], bstart[b + 1]):
                dx, dy, dz = x[j] - cx, y[j] - cy, z[j] - cz
                d = (dx * dx + dy * dy) + dz * dz
                if d < dist[j]:
                    dist[j] = d
                if dist[j] > best or (dist[j] == best and order[j] < arg):
                    best, arg = dist[j], order[j]
            far_dist[b], far_idx[b] = best, arg
        best, pick = -1.0, n
        for b in range(nb):
            if far_dist[b] > best or (far_dist[b] == best and far_idx[b] < pick):
                best, pick = far_dist[b], far_idx[b]
    return picks


@njit(cache=True, nogil=True)
def _point_grid(points: np.ndarray, per_cell: int):
    """points (N, 3) bucketed on a square (x, y) grid of about per_cell points a cell: float64
    coordinates in bucket order, that order, each cell's start, the grid's corner, cell size, shape,
    and a scratch buffer for one ring's cells."""
    n = points.shape[0]
    x0 = points[:, 0].astype(np.float64)
    y0 = points[:, 1].astype(np.float64)
    z0 = points[:, 2].astype(np.float64)
    lx, ly = x0.min(), y0.min()
    ex, ey = x0.max() - lx, y0.max() - ly
    h = np.sqrt(max(ex * ey, 1e-24) * per_cell / n)
    h = max(h, ex / 4096.0, ey / 4096.0, 1e-12)  # at most 4096 cells along an axis
    gx, gy = int(ex / h) + 1, int(ey / h) + 1
    order, cstart = _grid_order(x0, y0, h, h, gx, gy)
    cells = np.empty(gx * gy, np.int64)  # scratch: the cells of one ring (_ring_cells)
    return x0[order], y0[order], z0[order], order, cstart, lx, ly, h, gx, gy, cells


@njit(cache=True, nogil=True)
def _home_cell(grid, qx: float, qy: float) -> tuple[int, int]:
    """The grid cell of (qx, qy), clamped to the grid (a query outside it starts at its edge)."""
    lx, ly, h, gx, gy = grid[5], grid[6], grid[7], grid[8], grid[9]
    cx = min(max(int(np.floor((qx - lx) / h)), 0), gx - 1)
    return cx, min(max(int(np.floor((qy - ly) / h)), 0), gy - 1)


@njit(cache=True, nogil=True)
def _ring_cells(grid, cx: int, cy: int, ring: int) -> int:
    """How many cells of ring `ring` (the cells `ring` steps from (cx, cy) in x or y, whichever is
    farther) lie inside the grid; they go into the grid's scratch buffer, grid[10]."""
    gx, gy, cells = grid[8], grid[9], grid[10]
    n = 0
    for ix in range(max(cx - ring, 0), min(cx + ring, gx - 1) + 1):
        x_edge = ix == cx - ring or ix == cx + ring
        for iy in range(max(cy - ring, 0), min(cy + ring, gy - 1) + 1):
            if x_edge or iy == cy - ring or iy == cy + ring:
                cells[n] = ix * gy + iy
                n += 1
    return n


@njit(cache=True, nogil=True)
def _rings_done(grid, cx: int, cy: int, ring: int, limit: float) -> bool:
    """Whether a ring search from cell (cx, cy) with this bound on d2 can stop before ring `ring`:
    it lies at least (ring - 1) cells from the query wherever that is (with a margin over
    rounding), or the rings before it cover the whole grid."""
    h, gx, gy = grid[7], grid[8], grid[9]
    if ring > 1 and ((ring - 1) * h) ** 2 * (1.0 - 1e-9) > limit:
        return True
    return cx - ring < 0 and cy - ring < 0 and cx + ring >= gx and cy + ring >= gy


@njit(cache=True, nogil=True)
def _nearest_in_grid(grid, qx, qy, qz, k, limit, best, best2, best_idx) -> int:
    """The k nearest of the grid's points to (qx, qy, qz) among those with squared distance at
    most `limit`, into best / best2 / best_idx (nearest first, ranked by (sqrt(d2), index));
    returns how many were found (k, or fewer when the limit leaves fewer)."""
    x, y, z, order, cstart, cells = grid[0], grid[1], grid[2], grid[3], grid[4], grid[10]
    cx, cy = _home_cell(grid, qx, qy)
    found, ring = 0, 0
    while not _rings_done(grid, cx, cy, ring, limit):
        for t in range(_ring_cells(grid, cx, cy, ring)):
            c = cells[t]
            for j in range(cstart[c], cstart[c + 1]):
                dx, dy, dz = x[j] - qx, y[j] - qy, z[j] - qz
                d2 = (dx * dx + dy * dy) + dz * dz
                if d2 > limit:
                    continue
                d, oj = np.sqrt(d2), order[j]
                if found < k:
                    p = found
                    found += 1
                elif d < best[k - 1] or (d == best[k - 1] and oj < best_idx[k - 1]):
                    p = k - 1
                else:
                    continue
                while p > 0 and (best[p - 1] > d or (best[p - 1] == d and best_idx[p - 1] > oj)):
                    best[p], best2[p], best_idx[p] = best[p - 1], best2[p - 1], best_idx[p - 1]
                    p -= 1
                best[p], best2[p], best_idx[p] = d, d2, oj
                if found == k:
                    limit = min(limit, best2[k - 1] * (1.0 + _TIE_SLACK) + 1e-300)
        ring += 1
    return found


@njit(cache=True, nogil=True)
def nearest_neighbours(query: np.ndarray, points: np.ndarray, k: int, per_cell: int) -> np.ndarray:
    """Indices (Q, k) of the k nearest of points (N, 3) to each query (Q, 3), nearest first, ranked
    by (sqrt((dx^2 + dy^2) + dz^2) in float64, index); k <= N.

    Points are bucketed on a square (x, y) grid of about per_cell points a cell; each query visits
    rings of cells around its own until the next ring is farther than its k-th neighbour. k = 3
    (every interpolation) first tries the 3 x 3 cells around the query (`_three_nearest_rows`), or,
    where the queries come in runs of equal (x, y) (the kernel lattice's node columns), walks the
    rings once a run (`_three_nearest_columns`).
    """
    grid = _point_grid(points, per_cell)
    out = np.empty((query.shape[0], k), np.int64)
    best, best2, best_idx = np.empty(k), np.empty(k), np.empty(k, np.int64)
    if k == 3:
        if query.shape[0] >= 2 * _column_runs(query):
            _three_nearest_columns(grid, query, out)
        else:
            _three_nearest_rows(grid, query, out, best, best2, best_idx)
        return out
    for r in range(query.shape[0]):
        q = query[r]
        _nearest_in_grid(
            grid, np.float64(q[0]), np.float64(q[1]), np.float64(q[2]), k, np.inf, best, best2, best_idx
        )
        out[r, :] = best_idx
    return out


@njit(cache=True, nogil=True)
def _neighbourhoods(grid):
    """Each cell's 3 x 3 neighbourhood of points, copied contiguously: each cell's start, the
    points' float64 coordinates and grid slots (so a query scans one flat run)."""
    x, y, z, cstart, gx, gy = grid[0], grid[1], grid[2], grid[4], grid[8], grid[9]
    start = np.zeros(gx * gy + 1, np.int64)
    for ix in range(gx):
        for iy in range(gy):
            n = 0
            for jx in range(max(ix - 1, 0), min(ix + 1, gx - 1) + 1):
                n += cstart[jx * gy + min(iy + 1, gy - 1) + 1] - cstart[jx * gy + max(iy - 1, 0)]
            start[ix * gy + iy + 1] = start[ix * gy + iy] + n
    nx, ny, nz = np.empty(start[-1]), np.empty(start[-1]), np.empty(start[-1])
    slot = np.empty(start[-1], np.int64)
    for ix in range(gx):
        for iy in range(gy):
            p = start[ix * gy + iy]
            for jx in range(max(ix - 1, 0), min(ix + 1, gx - 1) + 1):
                for j in range(cstart[jx * gy + max(iy - 1, 0)], cstart[jx * gy + min(iy + 1, gy - 1) + 1]):
                    nx[p], ny[p], nz[p], slot[p] = x[j], y[j], z[j], j
                    p += 1
    return start, nx, ny, nz, slot


@njit(cache=True, nogil=True)
def _three_nearest_rows(grid, query, out, best, best2, best_idx) -> None:
    """out (Q, 3) = the three nearest grid points of each query, as the ring search finds them.

    The ring search always visits the 3 x 3 cells around the query and stops there when the third
    nearest is within one cell size or those cells are the whole grid (`_rings_done` at ring 2).
    So this scans that neighbourhood (one flat run per cell, `_neighbourhoods`), keeping the three
    smallest squared distances with min/max (no branches, no square roots), and where the rule
    holds ranks the few points within the third's bound (plus the ties' slack) exactly, as the ring
    search does; elsewhere (a third neighbour farther than a cell, fewer than three points near)
    it runs the ring search.
    """
    order, gy = grid[3], grid[9]
    start, nx, ny, nz, slot = _neighbourhoods(grid)
    d2s = np.empty(max(1, np.max(start[1:] - start[:-1])))
    for r in range(query.shape[0]):
        qx, qy, qz = np.float64(query[r, 0]), np.float64(query[r, 1]), np.float64(query[r, 2])
        cx, cy = _home_cell(grid, qx, qy)
        s = start[cx * gy + cy]
        n = start[cx * gy + cy + 1] - s
        a1 = a2 = a3 = np.inf
        for j in range(n):
            dx, dy, dz = nx[s + j] - qx, ny[s + j] - qy, nz[s + j] - qz
            d2 = (dx * dx + dy * dy) + dz * dz
            d2s[j] = d2
            a3 = min(a3, max(a2, d2))
            a2 = min(a2, max(a1, d2))
            a1 = min(a1, d2)
        limit = a3 * (1.0 + _TIE_SLACK) + 1e-300
        if n < 3 or not _rings_done(grid, cx, cy, 2, limit):
            _nearest_in_grid(grid, qx, qy, qz, 3, np.inf, best, best2, best_idx)
        else:
            found = 0
            for j in range(n):
                d2 = d2s[j]
                if d2 > limit:
                    continue
                # _nearest_in_grid's ranked insertion, written out: as one shared njit helper
                # (inlined or not) it made these searches 20-30 % slower.
                d, oj = np.sqrt(d2), order[slot[s + j]]
                if found < 3:
                    p = found
                    found += 1
                elif d < best[2] or (d == best[2] and oj < best_idx[2]):
                    p = 2
                else:
                    continue
                while p > 0 and (best[p - 1] > d or (best[p - 1] == d and best_idx[p - 1] > oj)):
                    best[p], best2[p], best_idx[p] = best[p - 1], best2[p - 1], best_idx[p - 1]
                    p -= 1
                best[p], best2[p], best_idx[p] = d, d2, oj
        out[r, 0], out[r, 1], out[r, 2] = best_idx[0], best_idx[1], best_idx[2]


@njit(cache=True, nogil=True)
def _column_runs(query: np.ndarray) -> int:
    """How many runs of consecutive queries share their (x, y)."""
    runs = 1
    for r in range(1, query.shape[0]):
        if query[r, 0] != query[r - 1, 0] or query[r, 1] != query[r - 1, 1]:
            runs += 1
    return runs


@njit(cache=True, nogil=True)
def _three_nearest_columns(grid, query: np.ndarray, out: np.ndarray) -> None:
    """out (Q, 3) = the three nearest grid points of each query, for queries in runs of equal
    (x, y): each run walks the rings once, as far as its farthest-reaching member needs, with
    dx^2 + dy^2 computed once a point and each member's (dx^2 + dy^2) + dz^2 the same value the
    ring search computes; each member keeps its own ranked three and bound, so each gets the ring
    search's answer (the extra rings a run walks for its other members hold nothing within its
    bound). The kernel lattice's nodes come as columns (about 5 a column): 1.9 -> 1.1 ms for 3,900.
    """
    x, y, z, order, cstart, cells = grid[0], grid[1], grid[2], grid[3], grid[4], grid[10]
    n = query.shape[0]
    bd, bq, bi = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3), np.int64)  # d, d2, index
    found, limit = np.zeros(n, np.int64), np.full(n, np.inf)
    r0 = 0
    while r0 < n:
        r1 = r0 + 1
        while r1 < n and query[r1, 0] == query[r0, 0] and query[r1, 1] == query[r0, 1]:
            r1 += 1
        qx, qy = np.float64(query[r0, 0]), np.float64(query[r0, 1])
        cx, cy = _home_cell(grid, qx, qy)
        ring = 0
        while True:
            reach = 0.0  # the ring search's stops, for the member that reaches farthest
            for r in range(r0, r1):
                reach = max(reach, limit[r])
            if _rings_done(grid, cx, cy, ring, reach):
                break
            for t in range(_ring_cells(grid, cx, cy, ring)):
                c = cells[t]
                for j in range(cstart[c], cstart[c + 1]):
                    dx, dy = x[j] - qx, y[j] - qy
                    dxy = dx * dx + dy * dy
                    if dxy > reach:
                        continue  # beyond every member's bound
                    oj = order[j]
                    for r in range(r0, r1):
                        dz = z[j] - np.float64(query[r, 2])
                        d2 = dxy + dz * dz
                        if d2 > limit[r]:
                            continue
                        # _nearest_in_grid's ranked insertion, per member (see
                        # _three_nearest_rows on why it is written out).
                        d, f = np.sqrt(d2), found[r]
                        if f < 3:
                            p = f
                            found[r] = f + 1
                        elif d < bd[r, 2] or (d == bd[r, 2] and oj < bi[r, 2]):
                            p = 2
                        else:
                            continue
                        while p > 0 and (bd[r, p - 1] > d or (bd[r, p - 1] == d and bi[r, p - 1] > oj)):
                            bd[r, p], bq[r, p], bi[r, p] = (
                                bd[r, p - 1],
                                bq[r, p - 1],
                                bi[r, p - 1],
                            )
                            p -= 1
                        bd[r, p], bq[r, p], bi[r, p] = d, d2, oj
                        if found[r] == 3:
                            limit[r] = min(limit[r], bq[r, 2] * (1.0 + _TIE_SLACK) + 1e-300)
            ring += 1
        r0 = r1
    out[:, :] = bi


@njit(cache=True, nogil=True)
def squared_distances(query: np.ndarray, points: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """float32 squared distances (Q, k) from each query (Q, 3) to its points idx (Q, k), as torch
    computes ((points[idx] - query) ** 2).sum(-1) on float32 tensors: (dx^2 + dy^2) + dz^2."""
    out = np.empty(idx.shape, np.float32)
    for r in range(idx.shape[0]):
        for j in range(idx.shape[1]):
            i = idx[r, j]
            dx = points[i, 0] - query[r, 0]
            dy = points[i, 1] - query[r, 1]
            dz = points[i, 2] - query[r, 2]
            out[r, j] = (dx * dx + dy * dy) + dz * dz
    return out


@njit(cache=True, nogil=True)
def ball_groups(
    centres: np.ndarray, points: np.ndarray, radius: float, nsample: int, per_cell: int
) -> np.ndarray:
    """pack_affordance.network.point_ops.ball_query on float32 clouds, bit for bit: each centre's nsample
    nearest points (the k-NN order), those whose float32 squared distance ((dx^2 + dy^2) + dz^2,
    as torch computes it) exceeds the float32 radius^2 replaced by the nearest point.

    The search is bounded by the radius from the start (with a margin that float32 rounding cannot
    cross): a point beyond it would only be replaced. Where nothing lies within the bound, the
    nearest point is searched without one.
    """
    grid = _point_grid(points, per_cell)
    r2 = np.float32(radius * radius)  # torch compares a float32 tensor with the float in float32
    bound = np.float64(radius) * np.float64(radius) * (1.0 + 1e-4) + 1e-12
    out = np.empty((centres.shape[0], nsample), np.int64)
    best, best2, best_idx = np.empty(nsample), np.empty(nsample), np.empty(nsample, np.int64)
    for r in range(centres.shape[0]):
        c = centres[r]
        qx, qy, qz = np.float64(c[0]), np.float64(c[1]), np.float64(c[2])
        found = _nearest_in_grid(grid, qx, qy, qz, nsample, bound, best, best2, best_idx)
        if found == 0:
            found = _nearest_in_grid(grid, qx, qy, qz, 1, np.inf, best, best2, best_idx)
        out[r, :found] = best_idx[:found]
        out[r, found:] = best_idx[0]
    inside = squared_distances(centres, points, out) <= r2
    for r in range(centres.shape[0]):
        for j in range(nsample):
            if not inside[r, j]:
                out[r, j] = out[r, 0]
    return out


@njit(cache=True, nogil=True)
def lattice_layout(positions: np.ndarray, spacing: float, dense_nodes: int):
    """pack_affordance.network.lattice's layout of float32 positions (B, P, 3) on a lattice of this spacing,
    computed exactly as its torch version (the same roundings, in the same order): corner rows
    (B, P, 8) of the node table, trilinear weights (B, P, 8), the node table's used rows (sorted),
    each used node's scene and position (float32), and the table's row count."""
    b, p = positions.shape[0], positions.shape[1]
    cell = np.empty((b, p, 3), np.int64)
    weight = np.empty((b, p, 8), np.float32)
    pair = np.empty(6, np.float32)  # (1 - f, f) per axis, in float32 like the torch version
    low = np.full(3, np.iinfo(np.int64).max)
    high = np.full(3, np.iinfo(np.int64).min)
    for i in range(b):
        for j in range(p):
            for a in range(3):
                scaled = np.float64(positions[i, j, a]) / spacing
                base = np.floor(scaled)
                c = np.int64(base)
                cell[i, j, a] = c
                low[a], high[a] = min(low[a], c), max(high[a], c)
                pair[2 * a + 1] = scaled - base
                pair[2 * a] = np.float32(1.0) - pair[2 * a + 1]
            for cx in range(2):
                for cy in range(2):
                    xy = pair[cx] * pair[2 + cy]
                    for cz in range(2):
                        weight[i, j, 4 * cx + 2 * cy + cz] = xy * pair[4 + cz]
    e0, e1, e2 = high[0] - low[0] + 2, high[1] - low[1] + 2, high[2] - low[2] + 2  # far corners too
    s0, s1 = e1 * e2, e2
    per_scene = e0 * e1 * e2
    corner = np.empty((b, p, 8), np.int64)
    for i in range(b):
        for j in range(p):
            key = (cell[i, j, 0] - low[0]) * s0 + (cell[i, j, 1] - low[1]) * s1 + (cell[i, j, 2] - low[2])
            key += i * per_scene
            for cx in range(2):
                for cy in range(2):
                    for cz in range(2):
                        corner[i, j, 4 * cx + 2 * cy + cz] = key + cx * s0 + cy * s1 + cz
    if b * per_scene <= dense_nodes:
        used = np.zeros(b * per_scene, np.bool_)
        for key in corner.ravel():
            used[key] = True
        rows = np.flatnonzero(used)
        table_rows = b * per_scene
    else:
        flat = corner.ravel()
        rows = np.unique(flat)
        corner = np.searchsorted(rows, flat).reshape(b, p, 8)
        table_rows = len(rows)
    node_batch = rows // per_scene
    node_xyz = np.empty((len(rows), 3), np.float32)
    for r in range(len(rows)):
        local = rows[r] % per_scene
        node_xyz[r, 0] = np.float64(local // s0 + low[0]) * spacing
        node_xyz[r, 1] = np.float64((local // s1) % e1 + low[1]) * spacing
        node_xyz[r, 2] = np.float64(local % e2 + low[2]) * spacing
    return corner, weight, rows, node_batch, node_xyz, table_rows


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel now, on a tiny cloud: the first call
    otherwise pays for it (about 10 s here without a cache, 0.5 s with)."""
    cloud = np.linspace(0.0, 1.0, 48, dtype=np.float32).reshape(16, 3)
    for xyz in (cloud, cloud.astype(np.float64)):  # training and tests pass float64 clouds too
        farthest_point_order(xyz, 4, 0, FPS_POINTS_PER_BUCKET)
    idx = nearest_neighbours(cloud, cloud, 3, knn_points_per_cell(3))
    squared_distances(cloud, cloud, idx)
    ball_groups(cloud, cloud, 0.1, 4, KNN_POINTS_PER_CELL)
    lattice_layout(cloud[None], 0.25, 1 << 18)
