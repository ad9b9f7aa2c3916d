"""The network, dense inference, training on real simulated trials, and checkpoints."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from affordance_helpers import SMALL
from scipy.spatial import cKDTree

from pack_affordance.inference.box_fit import quarter_turn
from pack_affordance.inference.heatmap import Heatmap, top_k_positions
from pack_affordance.inference.predictor import CloudInputError, dense_affordance
from pack_affordance.network.checkpoint import (
    CheckpointError,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from pack_affordance.network.model import AffordanceNet, ModelConfig, yaw_rotate
from pack_affordance.training import augment
from pack_affordance.training.augment import AugmentConfig
from pack_affordance.training.data import load_dataset, make_batch, split_scenes
from pack_affordance.training.loop import batch_loss, positive_weight
from pack_affordance.training.metrics import average_precision, binary_metrics
from pack_msgs_py.box import BoxSpec


@pytest.fixture(scope="module")
def scene(sim):
    sim.reset(5, ["sugar_box", "apple", "pudding_box"], "semantic")
    return sim.observe(seed=5).cloud


@pytest.fixture(scope="module")
def apple(sim):
    return sim.item_cloud("apple", 2000)


def small_model(features: str = "xyzrgb", seed: int = 0, **changes) -> AffordanceNet:
    torch.manual_seed(seed)
    return AffordanceNet(ModelConfig.from_dict({**SMALL.to_dict(), "features": features, **changes})).eval()


def test_heatmap_covers_every_scene_point_with_values_in_unit_range(scene, apple):
    model = small_model()
    hm = dense_affordance(model, scene.xyz, scene.rgb, apple.xyz, apple.rgb, yaws=(0.0, np.pi / 2))
    n = len(scene.xyz)
    assert hm.scores.shape == (n,) and hm.yaw_index.shape == (n,)
    assert np.isfinite(hm.scores).all() and (hm.scores >= 0).all() and (hm.scores <= 1).all()
    assert hm.query_index.shape == (SMALL.query_points,) and hm.query_scores.shape == (2, SMALL.query_points)
    assert len(set(hm.query_index.tolist())) == SMALL.query_points
    # Scored points keep their own score (best over yaws) after the interpolation back to all points.
    np.testing.assert_allclose(hm.scores[hm.query_index], hm.query_scores.max(0), atol=1e-4)
    assert hm.best_score == hm.scores.max() and set(np.unique(hm.yaw_index)) <= {0, 1}
    top = hm.top_k(5, min_distance=0.03)
    assert top[0] == hm.best_index and len(top) == 5
    xy = hm.xyz[top, :2]
    assert (np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(5)).min() >= 0.03
    again = dense_affordance(model, scene.xyz, scene.rgb, apple.xyz, apple.rgb, yaws=(0.0, np.pi / 2))
    assert np.array_equal(hm.scores, again.scores)  # deterministic for a seed
    js = hm.best_json(3)
    assert js["best"]["index"] == hm.best_index and len(js["top_k"]) == 3


def test_dense_affordance_puts_a_training_model_and_any_training_part_in_eval_mode(scene, apple):
    model = small_model()
    want = dense_affordance(model, scene.xyz, scene.rgb, apple.xyz, apple.rgb).scores
    for training in (model, model.scene.sa[0].tail[0]):  # the whole network, or one batch norm in it
        training.train()
        got = dense_affordance(model, scene.xyz, scene.rgb, apple.xyz, apple.rgb).scores
        assert not any(m.training for m in model.modules()) and np.array_equal(got, want)


def test_heatmap_file_round_trip(scene, apple, tmp_path):
    hm = dense_affordance(small_model(), scene.xyz, scene.rgb, apple.xyz, apple.rgb)
    hm.save_npz(tmp_path / "h.npz")
    with np.load(tmp_path / "h.npz") as f:
        back = Heatmap(**{k: f[k] for k in f.files})
    assert np.array_equal(back.scores, hm.scores) and back.best_index == hm.best_index


def test_xyz_baseline_needs_no_colours(scene, apple):
    hm = dense_affordance(small_model("xyz"), scene.xyz, None, apple.xyz, None)
    assert hm.scores.shape == (len(scene.xyz),)


def test_bad_clouds_are_refused_with_a_reason(scene, apple):
    model = small_model()
    bad = scene.xyz.copy()
    bad[3] = np.nan
    with pytest.raises(CloudInputError, match="NaN"):
        dense_affordance(model, bad, scene.rgb, apple.xyz, apple.rgb)
    with pytest.raises(CloudInputError, match="empty"):
        dense_affordance(model, scene.xyz[:0], scene.rgb[:0], apple.xyz, apple.rgb)
    with pytest.raises(CloudInputError, match="no colours"):
        dense_affordance(model, scene.xyz, None, apple.xyz, apple.rgb)
    with pytest.raises(CloudInputError, match=r"\(N, 3\)"):
        dense_affordance(model, scene.xyz[:, :2], scene.rgb, apple.xyz, apple.rgb)
    with pytest.raises(CloudInputError, match="item cloud: rgb shape"):
        dense_affordance(model, scene.xyz, scene.rgb, apple.xyz, apple.rgb[:10])


def test_yaw_turns_the_kernel_about_z():
    pts = torch.tensor([[[1.0, 0.0, 0.2], [0.0, 2.0, 0.0]]])
    out = yaw_rotate(pts, torch.tensor([[np.pi / 2, np.pi]]))
    assert torch.allclose(out[0, 0], torch.tensor([[0.0, 1.0, 0.2], [-2.0, 0.0, 0.0]]), atol=1e-6)
    assert torch.allclose(out[0, 1], torch.tensor([[-1.0, 0.0, 0.2], [0.0, -2.0, 0.0]]), atol=1e-6)


def test_top_k_suppresses_neighbours():
    xyz = np.array([[0, 0, 0], [0.01, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], np.float32)
    assert top_k_positions(xyz, np.array([0.9, 0.8, 0.7, 0.1]), 3, 0.05).tolist() == [0, 2, 3]


def test_metrics_against_hand_computed_values():
    scores = np.array([0.9, 0.8, 0.6, 0.4, 0.3, 0.1])
    labels = np.array([1, 0, 1, 1, 0, 0], bool)
    m = binary_metrics(scores, labels)
    assert m["precision"] == pytest.approx(2 / 3) and m["recall"] == pytest.approx(2 / 3)
    assert m["accuracy"] == pytest.approx(4 / 6)
    assert m["ap"] == pytest.approx((1 + 2 / 3 + 3 / 4) / 3)
    assert average_precision(np.array([0.5, 0.5]), np.array([True, False])) == pytest.approx(0.5)
    assert positive_weight(0.2, "balanced") == pytest.approx(4.0)
    assert positive_weight(0.2, "sqrt") == pytest.approx(2.0) and positive_weight(0.2, "none") == 1.0


def test_batches_hold_every_trial_and_keep_query_points(tiny_dataset):
    data, shard = load_dataset(tiny_dataset, progress=False)
    train, val = split_scenes(shard)
    assert len(val) == 1 and len(train) == 9
    rng = np.random.default_rng(0)
    batch = make_batch(data, np.arange(3), SMALL, AugmentConfig(), rng)
    assert batch.scene_xyz.shape == (3, SMALL.scene_points, 3) and batch.scene_feats.shape[-1] == 6
    assert batch.item_xyz.shape == (3, SMALL.item_points, 3)
    assert int(batch.mask.sum()) == sum(len(data.trials_of(s)) for s in range(3))
    # Every query point is among the points the backbone sees (augmented the same way).
    for b in range(3):
        d = (batch.query_xyz[b][:, None] - batch.scene_xyz[b][None]).norm(dim=-1).min(1).values
        trial_xy_clipped = torch.from_numpy(data.trial_xyz[data.trials_of(b)])
        scene_xy = torch.from_numpy(data.scene_xyz[b][data.trial_point[data.trials_of(b)]])
        moved = (trial_xy_clipped - scene_xy).norm(dim=1)  # trial x, y are clipped to the box walls
        assert (d[: len(moved)] <= moved + 1e-5).all()
    assert (batch.scene_feats[..., 3:] <= 1).all() and (batch.scene_feats[..., 3:] >= 0).all()


def item_spin(batch_item: np.ndarray, item: np.ndarray) -> float:
    """The angle the batch's item cloud was turned by about z: its points matched to the item's by
    height and radius (which a turn keeps)."""
    key = lambda p: np.c_[np.hypot(p[:, 0], p[:, 1]), p[:, 2]]  # noqa: E731
    _, j = cKDTree(key(item)).query(key(batch_item))
    angle = np.arctan2(batch_item[:, 1], batch_item[:, 0]) - np.arctan2(item[j, 1], item[j, 0])
    far = np.hypot(item[j, 0], item[j, 1]) > 0.01  # the angle of a point on the axis is noise
    return float(np.median(np.angle(np.exp(1j * angle[far]))))


@pytest.mark.parametrize(("turns", "expected"), [(4, {0, 1, 2, 3}), (2, {0, 2})])
def test_box_turn_augmentation_turns_points_aims_and_yaws_together(tiny_dataset, turns, expected):
    data, _ = load_dataset(tiny_dataset, progress=False)
    still = {"depth_noise": 0.0, "holes": 0, "drop_fraction": 0.0, "brightness": 0.0, "channel_gain": 0.0}
    augment = AugmentConfig(box_turns=turns, colour_noise=0.0, **still)
    seen = set()
    for seed in range(10):
        batch = make_batch(data, np.arange(2), SMALL, augment, np.random.default_rng(seed))
        for b in range(2):
            trials = data.trials_of(b)
            aims = batch.query_xyz[b, : len(trials)].numpy()
            q = [
                q for q in range(4) if np.allclose(quarter_turn(aims, -q), data.trial_xyz[trials], atol=1e-6)
            ]
            assert len(q) == 1, "the aims are the trials' aims turned"
            seen.add(q[0])
            back = quarter_turn(batch.scene_xyz[b].numpy(), -q[0])  # the scene the same turn
            assert cKDTree(data.scene_xyz[b]).query(back)[0].max() < 1e-6
            spin = item_spin(batch.item_xyz[b].numpy(), data.item_xyz[data.scene_item[b]])
            yaw_off = batch.yaw[b, : len(trials)].numpy() + spin - data.trial_yaw[trials] - q[0] * np.pi / 2
            assert np.abs(np.angle(np.exp(1j * yaw_off))).max() < 1e-3, "the item turns with the box"
            np.testing.assert_array_equal(batch.label[b, : len(trials)].numpy(), data.label[trials])
    assert seen == expected
    with pytest.raises(ValueError, match="box_turns must be one of"):
        AugmentConfig(box_turns=3)


def test_quarter_turn_augmentation_needs_the_data_box_square(monkeypatch):
    """A quarter turn maps only a square box onto itself: refused for data packed in an oblong one."""
    monkeypatch.setattr(augment, "DEFAULT_BOX", BoxSpec(inner_x=0.4, inner_y=0.3))
    with pytest.raises(ValueError, match="needs a square box"):
        AugmentConfig(box_turns=4)
    assert AugmentConfig(box_turns=2).box_turns == 2  # every box has the half turn


def test_network_overfits_a_handful_of_trials(tiny_dataset):
    """Proof it can learn: training loss on four scenes' trials falls near zero."""
    data, _ = load_dataset(tiny_dataset, progress=False)
    torch.manual_seed(0)
    model = AffordanceNet(SMALL)
    batch = make_batch(data, np.arange(4), SMALL, None, np.random.default_rng(0))
    assert 0 < float(batch.label[batch.mask].mean()) < 1
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        loss, logits = batch_loss(model, batch, 1.0)
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.05 < first
    assert torch.equal((logits[batch.mask] > 0), batch.label[batch.mask] > 0.5)


def test_a_factored_network_learns_trials_and_the_rule_at_dense_points(tiny_dataset):
    """Rule points carry the rule's verdict at the item's expected rest there (computed from the
    unaugmented cloud), are among the points the backbone sees, and a factored network fits both
    its trials' scores and those points."""
    from pack_affordance.training.loop import training_loss_sum
    from pack_affordance.training.rule_targets import rule_targets

    data, _ = load_dataset(tiny_dataset, progress=False)
    config = ModelConfig.from_dict({**SMALL.to_dict(), "factored": True})
    batch = make_batch(data, np.arange(4), config, AugmentConfig(), np.random.default_rng(1), rule_points=16)
    assert batch.rule_xyz.shape == (4, 16, 3) and batch.rule_label.shape == (4, 16)
    for b in range(4):
        d = (batch.rule_xyz[b][:, None] - batch.scene_xyz[b][None]).norm(dim=-1).min(1).values
        assert (d < 1e-6).all()
    plain = make_batch(data, np.arange(4), config, None, np.random.default_rng(0), rule_points=16)
    for b in range(4):  # each target is the rule at its point with one of the scene's trial yaws
        xy = plain.rule_xyz[b, :, :2].numpy().astype(np.float64)
        yaws = np.unique(data.trial_yaw[data.trials_of(b)])
        verdicts = np.stack([rule_targets(data.rule_scenes[b], xy, np.full(len(xy), y)) for y in yaws])
        assert (verdicts == (plain.rule_label[b].numpy() > 0.5)).any(0).all()
    torch.manual_seed(0)
    model = AffordanceNet(config)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        loss_sum, weight = training_loss_sum(model, plain, 1.0)
        loss = loss_sum / weight
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.1 * first
    with torch.no_grad():
        logits = batch_loss(model, plain, 1.0)[1]
    assert torch.equal((logits[plain.mask] > 0), plain.label[plain.mask] > 0.5)


def test_checkpoint_round_trip(scene, apple, tmp_path):
    model = small_model(seed=3)
    path = save_checkpoint(tmp_path / "m.pt", model, {"note": "test"})
    back, info = load_checkpoint(path)
    assert info == {"note": "test"} and back.config == model.config
    a = dense_affordance(model, scene.xyz, scene.rgb, apple.xyz, apple.rgb)
    b = dense_affordance(back, scene.xyz, scene.rgb, apple.xyz, apple.rgb)
    assert np.array_equal(a.scores, b.scores)


def test_mismatched_or_corrupt_checkpoints_are_rejected(tmp_path):
    model = small_model()
    good = save_checkpoint(tmp_path / "good.pt", model)
    raw = read_checkpoint(good)

    def variant(name: str, **changes) -> str:
        torch.save({**raw, **changes}, tmp_path / name)
        return str(tmp_path / name)

    wider = {**raw["model_config"], "f1": 48}
    cases = {
        variant("arch.pt", model_config={**raw["model_config"], "architecture": "o2o/0"}): "architecture",
        variant("shape.pt", model_config=wider): "shape",
        variant("key.pt", model_config={**raw["model_config"], "dropout": 0.5}): "unknown model config keys",
        variant("version.pt", version=99): "version 99",
        variant("format.pt", format="something else"): "not a pack_affordance/checkpoint",
        variant(
            "weights.pt", state_dict={k: v for k, v in raw["state_dict"].items() if "critic" not in k}
        ): "missing",
    }
    nan_state = dict(raw["state_dict"])
    nan_state["critic.2.weight"] = torch.full_like(nan_state["critic.2.weight"], float("nan"))
    cases[variant("nan.pt", state_dict=nan_state)] = "NaN"
    (tmp_path / "trunc.pt").write_bytes(good.read_bytes()[:1000])
    cases[str(tmp_path / "trunc.pt")] = "corrupt"
    (tmp_path / "text.pt").write_text("not a checkpoint")
    cases[str(tmp_path / "text.pt")] = "corrupt"
    cases[str(tmp_path / "absent.pt")] = "does not exist"
    for path, reason in cases.items():
        with pytest.raises(CheckpointError, match=reason):
            load_checkpoint(path)


@pytest.mark.parametrize(
    ("kernel_query", "factored", "lattice"),
    [(False, False, 0.0), (True, False, 0.0), (False, True, 0.0), (False, False, 0.02)],
)
def test_score_yaws_equals_score_with_every_query_at_each_yaw(scene, apple, kernel_query, factored, lattice):
    """The dense path (batch norms folded, one embedding_bag per block, blocks of queries) gives
    the same logits as the trial-scoring path with the yaw repeated per query; so does its
    unfused form (what runs while gradients are recorded); with and without the query position
    in the kernel MLP, with the factored critic, and with the kernel reading a lattice."""
    from pack_affordance.network import model as model_module

    model = small_model(kernel_query=kernel_query, factored=factored, kernel_lattice=lattice)
    if kernel_query or factored or lattice:  # random batch-norm statistics, so the folding is exercised
        for m in model.kernel_tail.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
    sx = torch.as_tensor(np.stack([scene.xyz[:1500], scene.xyz[1500:3000]]))  # a batch of two
    sf = torch.cat(
        [sx, torch.as_tensor(np.stack([scene.rgb[:1500], scene.rgb[1500:3000]])).float() / 255], -1
    )
    ix = torch.as_tensor(np.stack([apple.xyz[:256], apple.xyz[256:512]]))
    ifeat = torch.cat(
        [ix, torch.as_tensor(np.stack([apple.rgb[:256], apple.rgb[256:512]])).float() / 255], -1
    )
    yaws = (0.0, 0.7, np.pi / 2)
    with torch.no_grad():
        enc, support = model.encode_scene(sx, sf)
        item = model.item(ix, ifeat)
        qx, qf = sx[:, :50], sf[:, :50]
        want = torch.stack([model.score(enc, support, item, qx, qf, torch.full((2, 50), y)) for y in yaws])
        got = model.score_yaws(enc, support, item, qx, qf, yaws)
    assert torch.allclose(got, want, atol=1e-5)
    small_blocks = pytest.MonkeyPatch()
    small_blocks.setattr(model_module, "HEAD_BLOCK_ROWS", 100)  # several blocks, a short last one
    with torch.no_grad():
        assert torch.allclose(model.score_yaws(enc, support, item, qx, qf, yaws), want, atol=1e-5)
    with torch.enable_grad():
        assert torch.allclose(model.score_yaws(enc, support, item, qx, qf, yaws), want, atol=1e-5)
    small_blocks.undo()


def test_a_lattice_read_shared_by_the_yaws_reads_what_each_yaw_reads_alone(scene, apple):
    """score_yaws reads the lattice once for every yaw's positions; the nodes are anchored, so
    each yaw's logits are those it gets scored on its own."""
    model = small_model(kernel_lattice=0.02)
    sx = torch.as_tensor(scene.xyz[None, :1500])
    sf = torch.cat([sx, torch.as_tensor(scene.rgb[None, :1500]).float() / 255], -1)
    ix = torch.as_tensor(apple.xyz[None, :256])
    ifeat = torch.cat([ix, torch.as_tensor(apple.rgb[None, :256]).float() / 255], -1)
    yaws = (0.0, 0.7, np.pi / 2)
    with torch.no_grad():
        enc, support = model.encode_scene(sx, sf)
        item = model.item(ix, ifeat)
        together = model.score_yaws(enc, support, item, sx[:, :60], sf[:, :60], yaws)
        alone = torch.cat([model.score_yaws(enc, support, item, sx[:, :60], sf[:, :60], (y,)) for y in yaws])
    assert torch.allclose(together, alone, atol=1e-6, rtol=0)


def test_compile_is_opt_in_and_reaches_the_kernel_head(monkeypatch, scene, apple, tmp_path):
    """compile=True (and --compile of the CLIs) hands the kernel head to torch.compile; without it
    nothing is compiled. torch.compile is stubbed here (a real compile takes tens of seconds; see
    the PACK_TEST_COMPILE test below)."""
    from pack_affordance.cli import predict as predict_cli
    from pack_affordance.inference.predictor import AffordancePredictor
    from pack_msgs_py.cloud_files import CloudFile, save_cloud

    compiled = []

    def fake_compile(fn=None, **kwargs):
        compiled.append(getattr(fn, "__name__", type(fn).__name__))
        return fn

    monkeypatch.setattr(torch, "compile", fake_compile)
    path = save_checkpoint(tmp_path / "m.pt", small_model())
    plain = AffordancePredictor(path)
    assert not plain.compiled and compiled == []
    fast = AffordancePredictor(path, compile=True)
    assert fast.compiled and "head_block" in compiled and len(compiled) == 2  # head_block, kernel_tail
    a = plain.predict(scene.xyz, scene.rgb, apple.xyz, apple.rgb)
    b = fast.predict(scene.xyz, scene.rgb, apple.xyz, apple.rgb)
    assert np.array_equal(a.scores, b.scores)
    compiled.clear()
    scene_file = save_cloud(tmp_path / "scene.npz", CloudFile(scene.xyz, scene.rgb))
    argv = [str(scene_file), "--item", "apple", "--checkpoint", str(path), "--out", str(tmp_path / "p")]
    assert predict_cli.main(argv) == 0 and compiled == []
    assert predict_cli.main([*argv, "--compile"]) == 0 and "head_block" in compiled


@pytest.mark.skipif(
    not os.environ.get("PACK_TEST_COMPILE"), reason="set PACK_TEST_COMPILE=1 (compiles, ~30 s)"
)
def test_compiled_predictor_gives_the_eager_heatmap(scene, apple, tmp_path):
    from pack_affordance.inference.predictor import AffordancePredictor

    path = save_checkpoint(tmp_path / "m.pt", small_model())
    eager = AffordancePredictor(path).predict(scene.xyz, scene.rgb, apple.xyz, apple.rgb, (0.0, np.pi / 2))
    fast = AffordancePredictor(path, compile=True)
    got = fast.predict(scene.xyz, scene.rgb, apple.xyz, apple.rgb, (0.0, np.pi / 2))
    np.testing.assert_allclose(got.scores, eager.scores, atol=1e-5)
    assert got.best_index == eager.best_index


def test_a_factored_score_is_the_product_of_its_two_probabilities():
    from pack_affordance.network.model import score_logit

    parts = torch.tensor([[0.3, -1.2], [4.0, 2.5], [-30.0, 40.0], [60.0, 60.0]])
    p = torch.sigmoid(score_logit(parts))
    want = torch.sigmoid(parts[:, 0]) * torch.sigmoid(parts[:, 1])
    assert torch.allclose(p, want, atol=1e-6) and torch.isfinite(score_logit(parts)).all()
    assert torch.equal(score_logit(parts[:, :1]), parts[:, 0])  # one output: the logit itself
    model = small_model(factored=True)
    assert model.critic[-1].out_features == 2 and small_model().critic[-1].out_features == 1
