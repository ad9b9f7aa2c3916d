"""Point operations and PointNet++ layers against brute-force references."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from pack_affordance.network import point_kernels, point_ops
from pack_affordance.network.lattice import lattice_read
from pack_affordance.network.point_ops import (
    ball_query,
    farthest_point_sample,
    gather_points,
    knn,
    three_nn_interpolate,
    three_nn_weights,
)
from pack_affordance.network.pointnet2 import FeaturePropagation, SetAbstraction, max_pool, mlp_tail, run_tail


def reference_fps(xyz: np.ndarray, k: int, start: int = 0) -> list[int]:
    """Greedy FPS with exact Euclidean distances and Python loops."""
    picked = [start]
    dist = np.linalg.norm(xyz - xyz[start], axis=1)
    while len(picked) < k:
        i = int(np.argmax(dist))
        picked.append(i)
        dist = np.minimum(dist, np.linalg.norm(xyz - xyz[i], axis=1))
    return picked


@pytest.fixture
def cloud() -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    return torch.rand(2, 700, 3, generator=g) * torch.tensor([0.4, 0.4, 0.2]) - torch.tensor([0.2, 0.2, 0.0])


def test_fps_matches_reference_on_both_backends(cloud):
    want = [reference_fps(c.numpy().astype(np.float64), 64) for c in cloud]
    assert farthest_point_sample(cloud, 64).tolist() == want  # CPU path (compiled loop)
    assert point_ops._fps_torch(cloud, 64, 0).tolist() == want  # the path GPUs take


def test_fps_does_not_skip_points_at_the_origin():
    # The common CUDA kernel ignores points with norm < 1e-3: here the origin is the farthest point.
    xyz = torch.tensor([[[0.5, 0.5, 0.5], [0.0, 0.0, 0.0], [0.45, 0.5, 0.5], [0.5, 0.45, 0.5]]])
    assert farthest_point_sample(xyz, 2)[0].tolist() == [0, 1]
    assert point_ops._fps_torch(xyz, 2, 0)[0].tolist() == [0, 1]
    tiny = torch.rand(1, 50, 3, generator=torch.Generator().manual_seed(1)) * 1e-4  # all within 0.1 mm
    for idx in (farthest_point_sample(tiny, 50), point_ops._fps_torch(tiny, 50, 0)):
        assert sorted(idx[0].tolist()) == list(range(50))


def test_fps_prefix_and_oversampling(cloud):
    full = farthest_point_sample(cloud, 32)
    assert torch.equal(farthest_point_sample(cloud, 8), full[:, :8])
    small = cloud[:, :5]
    idx = farthest_point_sample(small, 12)
    assert idx.shape == (2, 12) and set(idx[0].tolist()) == set(range(5))
    with pytest.raises(ValueError, match="B, N, 3"):
        farthest_point_sample(cloud[0], 4)


def test_knn_matches_brute_force_across_chunks(cloud, monkeypatch):
    monkeypatch.setattr(point_ops, "CHUNK", 64)  # force several chunks
    query = cloud[:, :300] + 0.01
    dist, idx = knn(query, cloud, 5)
    full = ((query[:, :, None] - cloud[:, None]) ** 2).sum(-1)
    ref_d, ref_i = full.sort(-1)
    assert torch.equal(idx, ref_i[..., :5])
    assert torch.allclose(dist, ref_d[..., :5], atol=1e-6)


def test_ball_query_keeps_members_inside_radius(cloud):
    centres = cloud[:, :40]
    r = 0.05
    idx = ball_query(centres, cloud, r, 16)
    members = gather_points(cloud, idx)
    d = (members - centres[:, :, None]).norm(dim=-1)
    assert (d <= r + 1e-6).all()
    full = (centres[:, :, None] - cloud[:, None]).norm(dim=-1)
    inside = (full <= r).sum(-1)
    for b in range(2):
        for s in range(40):
            got = set(idx[b, s].tolist())
            assert len(got) == min(int(inside[b, s]), 16)  # distinct members up to nsample, then padding
            assert idx[b, s, 0] == int(full[b, s].argmin())


def test_three_nn_interpolation_matches_reference(cloud):
    values = torch.randn(2, 700, 4, generator=torch.Generator().manual_seed(2))
    query = torch.rand(2, 90, 3, generator=torch.Generator().manual_seed(3)) * 0.3
    got = three_nn_interpolate(query, cloud, values)
    q, p, v = query.double().numpy(), cloud.double().numpy(), values.double().numpy()
    for b in range(2):
        for i in range(90):
            d = np.linalg.norm(p[b] - q[b, i], axis=1)
            nn = np.argsort(d)[:3]
            w = 1 / (d[nn] + 1e-8)
            np.testing.assert_allclose(
                got[b, i].numpy(), (v[b, nn] * (w / w.sum())[:, None]).sum(0), atol=1e-4
            )
    idx, w = three_nn_weights(query, cloud)
    assert torch.allclose(w.sum(-1), torch.ones(2, 90))
    # At a known point the interpolation returns that point's value.
    assert torch.allclose(three_nn_interpolate(cloud[:, :10], cloud, values), values[:, :10], atol=1e-4)


def test_set_abstraction_equals_the_naive_grouped_mlp(cloud):
    torch.manual_seed(0)
    sa = SetAbstraction(32, 0.08, 16, 4, [8, 8, 12]).eval()
    feats = torch.randn(2, 700, 4)
    centres, out, idx = sa(cloud, feats)
    group = ball_query(centres, cloud, 0.08, 16)
    grouped = torch.cat([gather_points(cloud, group) - centres[:, :, None], gather_points(feats, group)], -1)
    w = torch.cat([sa.first_xyz.weight, sa.first_feat.weight], 1)
    naive = sa.tail(grouped @ w.T).amax(2)
    assert torch.allclose(out, naive, atol=1e-5)
    assert torch.equal(centres, gather_points(cloud, idx))


def test_feature_propagation_equals_interpolate_then_mlp(cloud):
    torch.manual_seed(0)
    fp = FeaturePropagation(6, 3, [8, 8]).eval()
    coarse_xyz, coarse = cloud[:, :50], torch.randn(2, 50, 6)
    skip = torch.randn(2, 700, 3)
    out = fp(cloud, coarse_xyz, coarse, skip)
    up = three_nn_interpolate(cloud, coarse_xyz, coarse)
    w = torch.cat([fp.first_coarse.weight, fp.first_skip.weight], 1)
    naive = fp.tail(torch.cat([up, skip], -1) @ w.T)
    assert torch.allclose(out, naive, atol=1e-5)


# --- the exact searches: one definition on every path, ties to the lower index ----------------


def definition_knn(query: np.ndarray, points: np.ndarray, k: int) -> np.ndarray:
    """Nearest by sqrt((dx^2 + dy^2) + dz^2) in float64, ties to the lower index (stable sort)."""
    q, p = query.astype(np.float64), points.astype(np.float64)
    diff = p[None] - q[:, None]
    d = np.sqrt((diff[..., 0] ** 2 + diff[..., 1] ** 2) + diff[..., 2] ** 2)
    return np.argsort(d, axis=1, kind="stable")[:, :k]


def grid_cloud(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Points on a 1 cm grid (a camera's pixels on a plane: mirror-image neighbours tie exactly),
    shuffled, and queries on the grid, between grid points and above it."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(30), np.arange(30), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
    points = (g * 0.01).astype(np.float32)[rng.permutation(len(g))]
    on = points[rng.choice(len(points), 300)]
    between = on + np.float32(0.005)
    above = on + np.array([0, 0, 0.05], np.float32)
    return np.concatenate([on, between, above]), points


@pytest.mark.parametrize("k", [1, 3, 16])
def test_compiled_and_brute_force_searches_agree_on_ties_with_the_definition(k):
    query, points = grid_cloud(k)
    want = definition_knn(query, points, k)
    q, p = torch.from_numpy(query)[None], torch.from_numpy(points)[None]
    compiled = point_ops.knn_indices(q, p, k)[0].numpy()  # the CPU path
    brute = point_ops._knn_brute(q, p, k)[0].numpy()  # the path GPUs take
    assert np.array_equal(compiled, want) and np.array_equal(brute, want)
    near = definition_knn(query, points, k + 1)
    d = np.linalg.norm(points[near].astype(np.float64) - query[:, None], axis=-1)
    assert (d[:, k] == d[:, k - 1]).sum() > 50  # the grid makes ties at the cut, which the search must see


@pytest.mark.parametrize("per_cell", [1, 2, 4, 8])
def test_compiled_search_does_not_depend_on_the_grid_size(per_cell):
    query, points = grid_cloud(4)
    for k in (1, 3, 16):
        got = point_kernels.nearest_neighbours(query, points, k, per_cell)
        assert np.array_equal(got, definition_knn(query, points, k)), k


def test_three_nearest_on_small_grids_is_exact():
    """k = 3 takes the neighbourhood scan first: small clouds make grids of 1-4 cells a side, where
    a query's 3 x 3 cells may or may not be the whole grid, and queries far outside it."""
    rng = np.random.default_rng(11)
    for trial in range(300):
        n = int(rng.integers(3, 40))
        points = rng.uniform(0, 1, (n, 3)).astype(np.float32)
        points[:, 2] *= np.float32(rng.choice([0.0, 0.1, 1.0]))
        query = rng.uniform(-1.5, 2.5, (20, 3)).astype(np.float32)
        for per_cell in (1, 2, 4):
            got = point_kernels.nearest_neighbours(query, points, 3, per_cell)
            assert np.array_equal(got, definition_knn(query, points, 3)), (trial, per_cell)


def test_three_nearest_of_queries_in_columns_is_exact():
    """Queries in runs of equal (x, y), as the kernel lattice's nodes come (z fastest), take one
    ring walk a run: lattice nodes over a pixel-grid cloud (exact ties), some far above it, runs of
    one among them, and columns outside the cloud."""
    _, points = grid_cloud(5)
    rng = np.random.default_rng(12)
    columns = []
    for _ in range(120):
        xy = rng.integers(-5, 36, 2) * 0.01 + rng.choice([0.0, 0.005])
        heights = np.arange(int(rng.integers(1, 12))) * 0.01 + rng.choice([0.0, 0.02, 0.3])
        columns += [(xy[0], xy[1], zz) for zz in heights]
    query = np.asarray(columns, np.float32)
    assert len(query) >= 2 * point_kernels._column_runs(query)  # the column walk is taken
    for per_cell in (1, 2, 4):
        got = point_kernels.nearest_neighbours(query, points, 3, per_cell)
        assert np.array_equal(got, definition_knn(query, points, 3)), per_cell


def test_compiled_search_is_exact_for_any_layout():
    """Clouds the grid buckets badly: a line, one repeated point, queries far outside, k = N."""
    rng = np.random.default_rng(6)
    line = np.zeros((400, 3), np.float32)
    line[:, 0] = rng.uniform(0, 2, 400)
    same = np.tile(np.float32([[0.1, 0.2, 0.3]]), (50, 1))
    blob = rng.normal(size=(3000, 3)).astype(np.float32)
    cases = [
        (line[:100] + np.float32(0.01), line, 7),
        (rng.normal(size=(20, 3)).astype(np.float32), same, 5),
        (blob[:200] * np.float32(4), blob, 16),
        (blob[:30], blob[:40], 40),
    ]
    for query, points, k in cases:
        got = point_ops.knn_indices(torch.from_numpy(query)[None], torch.from_numpy(points)[None], k)
        assert np.array_equal(got[0].numpy(), definition_knn(query, points, k))


def test_knn_on_a_batch_and_with_k_above_n():
    query, points = grid_cloud(5)
    q = torch.from_numpy(np.stack([query[:200], query[200:400]]))
    p = torch.from_numpy(np.stack([points[:500], points[500:1000]]))
    dist, idx = knn(q, p, 4)
    for b in range(2):
        assert np.array_equal(idx[b].numpy(), definition_knn(q[b].numpy(), p[b].numpy(), 4))
    assert torch.equal(dist, ((gather_points(p, idx) - q[:, :, None]) ** 2).sum(-1))  # torch's float32 values
    dist, idx = knn(q[:, :3], p[:, :2], 4)  # k > N repeats the farthest
    assert idx.shape == (2, 3, 4) and (idx[..., 2:] == idx[..., 1:2]).all()


def definition_fps(xyz: np.ndarray, k: int, start: int) -> list[int]:
    """FPS by its definition: squared distances ((dx^2 + dy^2) + dz^2) in float64, first index on ties."""
    x, y, z = (xyz[:, i].astype(np.float64) for i in range(3))
    dist, picked = np.full(len(xyz), np.inf), [start]
    while len(picked) < k:
        dx, dy, dz = x - x[picked[-1]], y - y[picked[-1]], z - z[picked[-1]]
        dist = np.minimum(dist, (dx * dx + dy * dy) + dz * dz)
        picked.append(int(dist.argmax()))
    return picked


def test_bucketed_fps_picks_the_definitions_points_in_its_order():
    rng = np.random.default_rng(4)
    cloud = rng.uniform(-0.2, 0.2, (5000, 3)).astype(np.float32)
    for k, start in ((512, 0), (100, 17)):
        want = definition_fps(cloud, k, start)
        assert want == reference_fps(cloud.astype(np.float64), k, start)
        for per_bucket in (1, 7, 64, 10_000):  # the bucketing changes the work, never the picks
            assert point_kernels.farthest_point_order(cloud, k, start, per_bucket).tolist() == want
    assert farthest_point_sample(torch.from_numpy(cloud)[None], 512)[0].tolist() == definition_fps(
        cloud, 512, 0
    )
    # A pixel grid on planes: many points exactly as far, where the first index must win.
    _, grid = grid_cloud(2)
    assert farthest_point_sample(torch.from_numpy(grid)[None], 300, 5)[0].tolist() == definition_fps(
        grid, 300, 5
    )
    # Fewer distinct points than picks: the rest are the first point, at distance 0.
    dup = np.repeat(cloud[:300], 5, axis=0)
    got = farthest_point_sample(torch.from_numpy(dup)[None], 400)[0]
    assert got.tolist() == definition_fps(dup, 400, 0)
    assert len(set(dup[got[:300].numpy()].tobytes()[i : i + 12] for i in range(0, 3600, 12))) == 300


def test_embedding_bag_interpolation_equals_the_gather(cloud):
    values = torch.randn(2, 700, 5, generator=torch.Generator().manual_seed(6))
    query = torch.rand(2, 90, 3, generator=torch.Generator().manual_seed(7)) * 0.3
    idx, w = three_nn_weights(query, cloud)
    naive = (
        torch.gather(values, 1, idx.reshape(2, -1, 1).expand(-1, -1, 5)).reshape(2, 90, 3, 5) * w[..., None]
    ).sum(-2)
    with torch.no_grad():
        fast = point_ops.interpolate(values, idx, w)
    assert torch.allclose(fast, naive, atol=1e-6)
    values.requires_grad_(True)
    slow = point_ops.interpolate(values, idx, w)  # recorded: the gather, so gradients flow as before
    slow.sum().backward()
    assert torch.allclose(slow.detach(), naive, atol=1e-6) and values.grad is not None


def test_max_pool_equals_amax_in_value_and_in_the_gradient_of_duplicated_members():
    # A ball query pads a sparse ball with copies of one member: amax splits their gradient, max
    # gives it to one copy; gathered back to the point they came from, both sum to the same.
    torch.manual_seed(0)
    points = torch.randn(2, 10, 4, requires_grad=True)
    groups = torch.tensor([[0, 1, 2, 2, 2], [3, 3, 4, 5, 9]]).expand(2, 2, 5)

    def pooled(pool):
        points.grad = None
        members = gather_points(points.relu(), groups)  # (2, 2, 5, 4)
        out = pool(members, 2)
        (out * torch.arange(1.0, 5.0)).sum().backward()
        return out.detach(), points.grad.clone()

    value, grad = pooled(max_pool)
    ref_value, ref_grad = pooled(lambda x, dim: x.amax(dim))
    assert torch.equal(value, ref_value)
    torch.testing.assert_close(grad, ref_grad, rtol=1e-6, atol=1e-7)
    with torch.no_grad():  # no graph: amax itself
        assert torch.equal(max_pool(points, 1), points.amax(1))


def masked_knn_groups(
    centres: torch.Tensor, points: torch.Tensor, radius: float, nsample: int
) -> torch.Tensor:
    """ball_query's definition: the k-NN order, members outside the radius replaced by the nearest."""
    dist, idx = knn(centres, points, nsample)
    return torch.where(dist > radius * radius, idx[..., :1].expand_as(idx), idx)


def test_compiled_ball_groups_are_the_masked_knn_bit_for_bit():
    """Grid clouds put many points exactly on the radius (1 cm spacing, radii of whole cm), where
    the float32 test decides; centres off the cloud may have no point within the radius."""
    query, points = grid_cloud(3)
    p = torch.from_numpy(points)[None]
    far = torch.tensor([[[1.0, 1.0, 1.0], [-0.5, 0.1, 0.0]]])  # nothing within any radius below
    centres = torch.cat([torch.from_numpy(query)[None], far], 1)
    for radius, nsample in ((0.01, 8), (0.02, 16), (0.03, 32), (0.015, 5)):
        got = ball_query(centres, p, radius, nsample)
        assert torch.equal(got, masked_knn_groups(centres, p, radius, nsample)), (radius, nsample)
        on_radius = (knn(centres, p, nsample)[0] == np.float32(radius * radius)).sum()
        assert radius == 0.015 or on_radius > 0  # the boundary is exercised
    cloud = torch.rand(2, 500, 3, generator=torch.Generator().manual_seed(9))  # a batch, random
    assert torch.equal(
        ball_query(cloud[:, :60], cloud, 0.1, 24), masked_knn_groups(cloud[:, :60], cloud, 0.1, 24)
    )


def test_eval_tails_fold_their_batch_norms_and_follow_weight_changes():
    """Without a graph, an eval tail runs folded (BatchNormLast as one affine map, the Linear-BN
    pairs as one addmm each), kept while nothing changes and recomputed when anything does."""
    torch.manual_seed(0)
    tail = mlp_tail([8, 16, 12]).eval()
    for bn in (tail[0], tail[3], tail[6]):
        bn.running_mean.normal_()
        bn.running_var.uniform_(0.5, 2.0)
    x = torch.randn(5, 7, 8)
    plain = tail(x)  # with a graph: torch's batch norm, the reference
    with torch.no_grad():
        assert torch.allclose(run_tail(tail, x.clone()), plain, atol=1e-5)
        assert torch.allclose(
            tail[0](x), F.batch_norm(x.reshape(-1, 8), *bn_args(tail[0])).view(5, 7, 8), atol=1e-6
        )
        tail[2].weight.mul_(2.0)  # an optimiser step, in place
        tail[3].running_var.add_(1.0)  # a statistics update
        tail.load_state_dict({k: v.clone() for k, v in tail.state_dict().items()})
        changed = run_tail(tail, x.clone())
    assert torch.allclose(changed, tail(x), atol=1e-5) and not torch.allclose(changed, plain, atol=1e-3)


def bn_args(bn: torch.nn.BatchNorm1d) -> tuple:
    return bn.running_mean, bn.running_var, bn.weight, bn.bias, False, 0.0, bn.eps


def test_compiled_ops_refuse_non_finite_points_and_a_bad_start(cloud):
    """The compiled loops index by coordinates: a NaN is a clear error, never a wild write."""
    bad = cloud.clone()
    bad[0, 5, 1] = float("nan")
    bad[1, 7, 2] = float("inf")
    for call in (
        lambda: farthest_point_sample(bad, 16),
        lambda: knn(cloud[:, :10], bad, 3),
        lambda: knn(bad[:, :10], cloud, 3),
        lambda: ball_query(cloud[:, :10], bad, 0.05, 8),
        lambda: lattice_read(bad, cloud, 0.02),
    ):
        with pytest.raises(ValueError, match="finite: 2 are not"):
            call()
    with pytest.raises(ValueError, match="start must index"):
        farthest_point_sample(cloud, 4, start=700)
