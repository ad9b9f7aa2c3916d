"""Dense inference against the implementation it replaced: same scores, same best placement.

The faster point operations (KD-tree neighbour searches, embedding_bag interpolation, one search
shared by the yaws, Open3D's farthest point sampling, batch norm folded into the linear layers, a
cached item encoding) must not change what the shipped networks say. The reference below is the
pre-optimisation code path, kept verbatim as plain functions over the same modules: brute-force
kNN by the |a|^2 + |b|^2 - 2ab expansion with topk, gathers, the numpy FPS loop, and the model's
layer-by-layer composition. Inputs are generated from seeds here (box-like scenes, catalogue item
clouds, one scene from the simulator camera), so nothing is a frozen result.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pack_affordance.inference.heatmap import top_k_positions
from pack_affordance.inference.predictor import AffordancePredictor, dense_affordance, subsample
from pack_affordance.network.checkpoint import load_checkpoint, shipped_checkpoint
from pack_affordance.network.model import AffordanceNet, input_features, with_kernel_lattice, yaw_rotate
from pack_sim.assets.item_cloud import item_cloud

# --- the reference: today's code path, unoptimised -------------------------------------------


def ref_square_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    d = (a * a).sum(-1, keepdim=True) + (b * b).sum(-1).unsqueeze(1) - 2 * a @ b.transpose(1, 2)
    return d.clamp_min_(0.0)


def ref_fps(xyz: torch.Tensor, k: int) -> torch.Tensor:
    out = []
    for cloud in xyz.numpy():
        xt = np.ascontiguousarray(cloud.T, dtype=np.float64)
        sq = (xt * xt).sum(0)
        dist = np.full(cloud.shape[0], np.inf)
        take = min(k, cloud.shape[0])
        idx = np.empty(take, dtype=np.int64)
        far = 0
        for i in range(take):
            idx[i] = far
            np.minimum(dist, sq - 2.0 * (xt[:, far] @ xt) + sq[far], out=dist)
            far = int(dist.argmax())
        out.append(idx)
    idx = torch.from_numpy(np.stack(out))
    return idx[:, torch.arange(k) % idx.shape[1]] if idx.shape[1] < k else idx


def ref_gather(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    b = values.shape[0]
    flat = idx.reshape(b, -1)
    out = torch.gather(values, 1, flat.unsqueeze(-1).expand(-1, -1, values.shape[-1]))
    return out.reshape(*idx.shape, values.shape[-1])


def ref_knn(query: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    take = min(k, points.shape[1])
    idx = torch.cat(
        [
            ref_square_distance(query[:, s : s + 1024], points).topk(take, dim=-1, largest=False)[1]
            for s in range(0, query.shape[1], 1024)
        ],
        1,
    )
    dist = ((ref_gather(points, idx) - query.unsqueeze(2)) ** 2).sum(-1)
    if take < k:
        dist = torch.cat([dist, dist[..., -1:].expand(*dist.shape[:-1], k - take)], -1)
        idx = torch.cat([idx, idx[..., -1:].expand(*idx.shape[:-1], k - take)], -1)
    return dist, idx


def exact_knn(query: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The definition the new searches implement, by brute force: nearest by the float64 distance
    sqrt((dx^2 + dy^2) + dz^2), ties to the lower index; distances recomputed in float32.

    Candidates come from the float64 expansion |a|^2 + |b|^2 - 2ab (one matrix product, error
    under 1e-15 here); the exact distance ranks them, and a row where a point outside the
    candidates could come within that error of the k-th is sorted in full."""
    n = points.shape[1]
    take = min(k, n)
    fetch = min(take + 4, n)
    rows = []
    for b in range(query.shape[0]):
        p = points[b].double()
        for s in range(0, query.shape[1], 4096):
            q = query[b, s : s + 4096].double()
            approx = (q * q).sum(-1, keepdim=True) + (p * p).sum(-1) - 2 * q @ p.T
            vals, cand = approx.topk(fetch, dim=-1, largest=False, sorted=True)
            diff = p[cand] - q[:, None]
            d = ((diff[..., 0] ** 2 + diff[..., 1] ** 2) + diff[..., 2] ** 2).sqrt().numpy()
            cand = cand.numpy()
            order = np.lexsort((cand, d), axis=-1)
            cand, d = np.take_along_axis(cand, order, 1), np.take_along_axis(d, order, 1)
            unsure = vals[:, -1].numpy() <= d[:, take - 1] ** 2 + 1e-12 if fetch < n else []
            for r in np.flatnonzero(unsure):  # a point past the candidates could tie: sort the row
                diff = p - q[r]
                full = ((diff[:, 0] ** 2 + diff[:, 1] ** 2) + diff[:, 2] ** 2).sqrt()
                cand[r, :take] = torch.sort(full, stable=True)[1][:take].numpy()
            rows.append(torch.from_numpy(np.ascontiguousarray(cand[:, :take])))
    idx = torch.cat(rows).reshape(query.shape[0], query.shape[1], take)
    dist = ((ref_gather(points, idx) - query.unsqueeze(2)) ** 2).sum(-1)
    if take < k:
        dist = torch.cat([dist, dist[..., -1:].expand(*dist.shape[:-1], k - take)], -1)
        idx = torch.cat([idx, idx[..., -1:].expand(*idx.shape[:-1], k - take)], -1)
    return dist, idx


KNN = {"today": ref_knn, "exact": exact_knn}
_knn = ref_knn  # the search the reference composition uses (reference_dense sets it)


def ref_three_nn(query: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    dist, idx = _knn(query, points, 3)
    recip = 1.0 / (dist.sqrt() + 1e-8)
    return idx, recip / recip.sum(-1, keepdim=True)


def ref_interpolate(values: torch.Tensor, idx: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    return (ref_gather(values, idx) * w.unsqueeze(-1)).sum(-2)


def ref_sa(sa, xyz: torch.Tensor, feats: torch.Tensor):
    centre_idx = ref_fps(xyz, sa.npoint)
    centres = ref_gather(xyz, centre_idx)
    dist, idx = _knn(centres, xyz, sa.nsample)
    group = torch.where(dist > sa.radius * sa.radius, idx[..., :1].expand_as(idx), idx)
    per_point = sa.first_xyz(xyz) + sa.first_feat(feats)
    h = ref_gather(per_point, group) - sa.first_xyz(centres).unsqueeze(2)
    return centres, sa.tail(h).amax(2), centre_idx


def ref_fp(fp, fine_xyz, coarse_xyz, coarse_feats, skip):
    if coarse_xyz.shape[1] == 1:
        h = fp.first_coarse(coarse_feats).expand(-1, fine_xyz.shape[1], -1)
    else:
        idx, w = ref_three_nn(fine_xyz, coarse_xyz)
        h = ref_interpolate(fp.first_coarse(coarse_feats), idx, w)
    if fp.first_skip is not None and skip is not None:
        h = h + fp.first_skip(skip)
    return fp.tail(h)


def ref_abstract(stack, xyz, feats):
    levels, first_idx = [(xyz, feats)], None
    for sa in stack:
        centres, f, idx = ref_sa(sa, *levels[-1])
        first_idx = idx if first_idx is None else first_idx
        levels.append((centres, f))
    return levels, first_idx


def ref_encode_scene(model: AffordanceNet, xyz, feats):
    scene = model.scene
    levels, l1_idx = ref_abstract(scene.sa, xyz, feats)
    up = levels[-1][1]
    for fp, depth in zip(scene.fp[:-1], range(len(scene.sa) - 1, 0, -1)):
        up = ref_fp(fp, levels[depth][0], levels[depth + 1][0], up, levels[depth][1])
    enc = (levels[1][0], up)
    support = scene.out(ref_fp(scene.fp[-1], enc[0], enc[0], enc[1], ref_gather(feats, l1_idx)))
    return enc, support


def ref_encode_item(model: AffordanceNet, xyz, feats):
    item = model.item
    levels, first_idx = ref_abstract(item.sa, xyz, feats)
    bottleneck = item.global_sa(*levels[-1]).unsqueeze(1)
    up, up_xyz = bottleneck, torch.zeros_like(xyz[:, :1])
    kidx = first_idx[:, : item.kernel_points]
    kxyz, kfeats = ref_gather(xyz, kidx), ref_gather(feats, kidx)
    targets = [(lx, lf) for lx, lf in levels[1:]][::-1] + [(kxyz, kfeats)]
    for fp, (t_xyz, t_f) in zip(item.fp, targets):
        up = ref_fp(fp, t_xyz, up_xyz, up, t_f)
        up_xyz = t_xyz
    return kxyz, item.out(up), item.global_out(bottleneck.squeeze(1))


def ref_score(model: AffordanceNet, enc, support, item, qx, qf, yaw):
    b, q = qx.shape[:2]
    kxyz, kfeats, gfeat = item
    fs_query = model.scene.out(ref_fp(model.scene.fp[-1], qx, enc[0], enc[1], qf))
    offsets = yaw_rotate(kxyz, yaw)
    k = offsets.shape[2]
    positions = (qx.unsqueeze(2) + offsets).reshape(b, q * k, 3)
    idx, w = ref_three_nn(positions, enc[0])
    h = ref_interpolate(model.kernel_scene(support), idx, w).reshape(b, q, k, -1)
    h = h + model.kernel_item(kfeats).unsqueeze(1) + model.kernel_offset(offsets)
    f_so = model.kernel_tail(h).amax(2)
    f_g = gfeat.unsqueeze(1).expand(-1, q, -1)
    return model.critic(torch.cat([fs_query, f_g, f_so], -1)).squeeze(-1)


@torch.no_grad()
def reference_dense(model: AffordanceNet, sxyz, srgb, ixyz, irgb, yaws, seed: int = 0, knn: str = "today"):
    """dense_affordance as it was: scores (n,), yaw index (n,), query index (k,), query scores (Y, k),
    per-yaw scores (Y, n).

    knn="exact" swaps today's neighbour search for the exact definition and changes nothing else."""
    global _knn
    _knn = KNN[knn]
    cfg = model.config
    model.eval()

    def tensor(a):
        return torch.as_tensor(np.asarray(a, np.float32))[None]

    rng = np.random.default_rng(seed)
    sx = tensor(sxyz)
    sf = input_features(sx, None if srgb is None else tensor(srgb), cfg.features)
    ipick = subsample(len(ixyz), cfg.item_points, rng)
    ix = tensor(np.asarray(ixyz)[ipick])
    irgb_t = None if irgb is None else tensor(np.asarray(irgb)[ipick])
    pick = torch.as_tensor(subsample(sx.shape[1], cfg.scene_points, rng))
    enc, support = ref_encode_scene(model, sx[:, pick], sf[:, pick])
    item = ref_encode_item(model, ix, input_features(ix, irgb_t, cfg.features))
    k = min(cfg.query_points, sx.shape[1])
    q = ref_fps(sx, k)
    qx, qf = ref_gather(sx, q), ref_gather(sf, q)
    logits = torch.stack(
        [ref_score(model, enc, support, item, qx, qf, torch.full((1, k), float(y))) for y in yaws]
    )
    ny = len(yaws)
    idx, w = ref_three_nn(sx.expand(ny, -1, -1), qx.expand(ny, -1, -1))
    dense = ref_interpolate(logits[:, 0, :, None], idx, w)
    probs = torch.sigmoid(dense[..., 0])
    best, which = probs.max(0)
    return best.numpy(), which.numpy(), q[0].numpy(), torch.sigmoid(logits[:, 0]).numpy(), probs.numpy()


# --- fixed, seeded inputs --------------------------------------------------------------------


def box_scene(seed: int, n: int = 10000) -> tuple[np.ndarray, np.ndarray]:
    """A partial cloud like the camera's: a 0.4 m box floor and walls, two to four blocks and balls
    on the floor (top faces and upper halves only), flat colours per object with noise."""
    rng = np.random.default_rng(seed)
    parts, colours = [], []
    floor = np.column_stack([rng.uniform(-0.2, 0.2, (5000, 2)), rng.normal(0, 1e-3, 5000)])
    parts.append(floor)
    colours.append(np.tile(rng.integers(120, 200, 3), (len(floor), 1)))
    for wall in range(4):
        t = rng.uniform(-0.2, 0.2, 600)
        z = rng.uniform(0, 0.15, 600)
        s = 0.2 if wall % 2 else -0.2
        parts.append(np.column_stack([t, np.full(600, s), z] if wall < 2 else [np.full(600, s), t, z]))
        colours.append(np.tile(rng.integers(90, 160, 3), (600, 1)))
    for _ in range(rng.integers(2, 5)):
        c = rng.uniform(-0.12, 0.12, 2)
        if rng.random() < 0.5:
            half = rng.uniform(0.02, 0.06, 2)
            h = rng.uniform(0.03, 0.15)
            top = np.column_stack([c + rng.uniform(-1, 1, (2000, 2)) * half, np.full(2000, h)])
        else:
            r = rng.uniform(0.03, 0.05)
            v = rng.normal(size=(2000, 3))
            v[:, 2] = np.abs(v[:, 2])
            top = np.array([c[0], c[1], r]) + r * v / np.linalg.norm(v, axis=1, keepdims=True)
        parts.append(top)
        colours.append(np.clip(rng.integers(0, 256, 3) + rng.normal(0, 8, (len(top), 3)), 0, 255))
    xyz = np.concatenate(parts)
    rgb = np.concatenate(colours)
    keep = rng.choice(len(xyz), size=n, replace=False)
    return xyz[keep].astype(np.float32), rgb[keep].astype(np.uint8)


YAWS = (0.0, np.pi / 2)
CASES = [(11, "sugar_box", "developed"), (12, "apple", "baseline"), (13, "chips_can", "developed")]


def exact_read(model: AffordanceNet) -> AffordanceNet:
    """The network with the kernel's exact three-nearest read, the one the reference knows: the
    lattice read (pack_affordance.network.lattice) is a different function, tested on its own."""
    return with_kernel_lattice(model, 0.0) if model.config.kernel_lattice else model


@pytest.fixture(scope="module")
def models() -> dict[str, AffordanceNet]:
    return {
        name: exact_read(load_checkpoint(shipped_checkpoint(name))[0]) for name in ("developed", "baseline")
    }


def inputs_for(features: str, scene: tuple, item) -> tuple:
    sxyz, srgb = scene
    rgb = features == "xyzrgb"
    return sxyz, srgb if rgb else None, item.xyz, item.rgb if rgb else None


def assert_same_heatmap(hm, ref) -> None:
    """Equal within float tolerance, and the same chosen placement and candidates."""
    scores, which, qidx, qscores, _ = ref
    np.testing.assert_array_equal(hm.query_index, qidx)
    np.testing.assert_allclose(hm.query_scores, qscores, atol=1e-5, rtol=0)
    np.testing.assert_allclose(hm.scores, scores, atol=1e-5, rtol=0)
    best = int(np.argmax(scores))
    assert hm.best_index == best and hm.yaw_index[best] == which[best]
    assert hm.top_k(5).tolist() == top_k_positions(hm.xyz, scores, 5, 0.03).tolist()
    per_yaw = np.sort(ref[4], axis=0)
    decided = per_yaw[-1] - per_yaw[-2] > 1e-4  # the best yaw wins by more than rounding
    assert np.array_equal(hm.yaw_index[decided], which[decided])


@pytest.mark.parametrize(("seed", "item_name", "name"), CASES)
def test_dense_inference_equals_the_reference(models, seed, item_name, name):
    """Every lever but the neighbour ranking is exact: against the old composition with the exact
    search, scores agree to float rounding (measured: <= 3e-7)."""
    model = models[name]
    item = item_cloud(item_name, 10000, seed=seed)
    args = inputs_for(model.config.features, box_scene(seed), item)
    ref = reference_dense(model, *args, YAWS, seed=seed, knn="exact")
    assert_same_heatmap(dense_affordance(model, *args, YAWS, seed=seed), ref)


@pytest.fixture(scope="module")
def camera_scene(sim) -> tuple:
    sim.reset(1, ["cracker_box", "apple", "pudding_box", "orange"], "semantic")
    cloud = sim.observe(seed=1).cloud
    return (cloud.xyz, cloud.rgb), sim.item_cloud("sugar_box", 10000)


@pytest.mark.parametrize("name", ["developed", "baseline"])
def test_camera_scene_equals_the_reference(models, camera_scene, name):
    """A scene from the simulator camera (what the node and the benchmark score), both yaws."""
    model = models[name]
    args = inputs_for(model.config.features, *camera_scene)
    assert_same_heatmap(
        dense_affordance(model, *args, YAWS), reference_dense(model, *args, YAWS, knn="exact")
    )


@pytest.mark.parametrize("name", ["developed", "baseline"])
def test_against_todays_code_only_ties_move(models, camera_scene, name):
    """Against the old code as it was (float32 |a|^2 + |b|^2 - 2ab ranking with topk): the same
    chosen placement. A camera cloud is a pixel grid on planes, so neighbours often tie exactly;
    the old ranking broke those (and near-ties within its 1e-5 relative rounding error) by noise,
    the exact search by index. Where the choice flips, that point's interpolation takes another,
    equally near neighbour, and scores there move (by up to 0.5 at single points; 0.0006 to 0.0009
    on average over 40 random scenes, where the best placement stayed the same in 79 of 80)."""
    model = models[name]
    args = inputs_for(model.config.features, *camera_scene)
    hm = dense_affordance(model, *args, YAWS)
    scores, which, qidx, _, _ = reference_dense(model, *args, YAWS, knn="today")
    best = int(np.argmax(scores))
    assert hm.best_index == best and hm.yaw_index[best] == which[best]
    np.testing.assert_array_equal(hm.query_index, qidx)
    assert np.abs(hm.scores - scores).mean() < 0.005
    # On the synthetic scenes (random floats: no exact ties) today's code and the new agree, but
    # for near-ties within the old ranking's float32 rounding, which still flip a neighbour at a
    # few points (3 of 10,000 for the semantic-heads developed model, by at most 1.5e-5; the new
    # code equals the exact definition, test_dense_inference_equals_the_reference).
    item = item_cloud("sugar_box", 10000, seed=11)
    args = inputs_for(model.config.features, box_scene(11), item)
    old = reference_dense(model, *args, YAWS, seed=11, knn="today")
    moved = np.abs(dense_affordance(model, *args, YAWS, seed=11).scores - old[0])
    assert (moved > 1e-5).mean() <= 1e-3 and moved.max() < 1e-3, (int((moved > 1e-5).sum()), moved.max())


def test_predictor_reuses_the_item_encoding_across_scenes():
    """The item backbone runs once per item: a second scene with the same item (a new array with
    the same content, as the node passes it) reuses it, and the heatmaps equal fresh ones."""
    predictor = AffordancePredictor(shipped_checkpoint("developed"))
    item = item_cloud("pudding_box", 10000, seed=4)
    scenes = [box_scene(21), box_scene(22)]
    first = predictor.predict(*scenes[0], item.xyz, item.rgb, YAWS)
    assert predictor.item_cache_info() == {"hits": 0, "misses": 1, "size": 1}
    second = predictor.predict(*scenes[1], item.xyz.copy(), item.rgb.copy(), YAWS)
    assert predictor.item_cache_info() == {"hits": 1, "misses": 1, "size": 1}
    for hm, scene in zip((first, second), scenes):
        fresh = dense_affordance(predictor.model, *scene, item.xyz, item.rgb, YAWS)
        assert np.array_equal(hm.scores, fresh.scores) and np.array_equal(hm.yaw_index, fresh.yaw_index)
    # Explicitly encoded once, passed to every prediction: the same result, no cache look-up.
    encoded = predictor.encode_item(item.xyz, item.rgb)
    third = predictor.predict(*scenes[1], item.xyz, item.rgb, YAWS, item=encoded)
    assert np.array_equal(third.scores, second.scores)
    # A different item (or seed: another item subset) is encoded anew.
    other = item_cloud("apple", 10000, seed=4)
    predictor.predict(*scenes[0], other.xyz, other.rgb, YAWS)
    predictor.predict(*scenes[0], item.xyz, item.rgb, YAWS, seed=1)
    assert predictor.item_cache_info()["misses"] == 3
