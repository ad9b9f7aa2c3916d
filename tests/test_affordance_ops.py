"""Point operations and PointNet++ layers against brute-force references."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pack_affordance import point_ops
from pack_affordance.point_ops import (
    ball_query,
    farthest_point_sample,
    gather_points,
    knn,
    three_nn_interpolate,
    three_nn_weights,
)
from pack_affordance.pointnet2 import FeaturePropagation, SetAbstraction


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
    assert farthest_point_sample(cloud, 64).tolist() == want  # CPU path (numpy loop)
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
