"""Auxiliary semantic targets: point classes from instance labels, distance fields, and a network
that learns them next to its trials without changing what it scores at inference."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from affordance_helpers import SMALL

from pack_affordance.network.checkpoint import load_checkpoint, save_checkpoint
from pack_affordance.network.model import AffordanceNet, ModelConfig
from pack_affordance.network.semantic_aux import BOX, FIELD_RANGE, HARD, SOFT, class_distances, point_classes
from pack_affordance.training.data import load_dataset, make_batch
from pack_affordance.training.loop import batch_loss, model_outputs, training_loss_sum


def test_point_classes_follow_each_points_item():
    instance = np.array([-1, 0, 1, 1, -2, 2], np.int16)
    assert point_classes(instance, [True, False, True]).tolist() == [BOX, HARD, SOFT, SOFT, BOX, HARD]
    assert point_classes(np.array([-1, -1]), []).tolist() == [BOX, BOX]
    with pytest.raises(ValueError, match="instance 3 but the scene has 2 items"):
        point_classes(np.array([3]), [True, False])


def test_class_distances_are_xy_distances_to_the_nearest_point_of_each_class_clipped():
    points = torch.tensor([[[0.0, 0.0, 0.0], [0.1, 0.0, 0.05], [0.0, 0.2, 0.0], [0.5, 0.5, 0.0]]])
    classes = torch.tensor([[BOX, HARD, SOFT, HARD]])
    centres = torch.tensor([[[0.0, 0.0, 0.3], [0.4, 0.5, 0.0]]])
    d = class_distances(centres, points, classes)[0]
    assert torch.allclose(d[0], torch.tensor([0.1, 0.2]) / FIELD_RANGE)  # height does not count
    assert torch.allclose(d[1], torch.tensor([0.1 / FIELD_RANGE, 1.0]))  # the soft point is past the range
    only_box = class_distances(centres, points, torch.full_like(classes, BOX))
    assert torch.equal(only_box, torch.ones_like(only_box))


def test_batches_carry_the_classes_of_the_points_the_backbone_sees(tiny_dataset):
    data, _ = load_dataset(tiny_dataset, progress=False)
    config = ModelConfig.from_dict({**SMALL.to_dict(), "semantic_aux": True})
    batch = make_batch(data, np.arange(3), config, None, np.random.default_rng(0), semantic=True)
    for b in range(3):
        full_xyz = torch.from_numpy(data.scene_xyz[b])
        nearest = torch.cdist(batch.scene_xyz[b], full_xyz).argmin(1)  # unaugmented: exact matches
        expected = torch.from_numpy(data.scene_class[b][nearest.numpy()]).long()
        assert torch.equal(batch.scene_class[b], expected)
        acting = data.rule_scenes[b].acting
        assert batch.acting_labels[b].tolist() == [float(acting.hard), float(acting.stackable)]
    assert (batch.scene_class == BOX).any() and (batch.scene_class != BOX).any()
    without = make_batch(data, np.arange(3), config, None, np.random.default_rng(0))
    with pytest.raises(ValueError, match="scene classes"):
        training_loss_sum(AffordanceNet(config), without, 1.0)


def test_a_network_learns_trials_and_semantic_targets_and_scores_like_a_plain_one(tiny_dataset, tmp_path):
    data, _ = load_dataset(tiny_dataset, progress=False)
    config = ModelConfig.from_dict({**SMALL.to_dict(), "semantic_aux": True})
    batch = make_batch(data, np.arange(4), config, None, np.random.default_rng(0), semantic=True)
    torch.manual_seed(0)
    model = AffordanceNet(config)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(120):
        loss_sum, weight = training_loss_sum(model, batch, 1.0, semantic_weight=1.0)
        loss = loss_sum / weight
        losses.append(float(loss.detach()))
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert losses[-1] < 0.2 * losses[0]
    model.eval()
    with torch.no_grad():
        placement, logits = batch_loss(model, batch, 1.0)
        _, heads = model_outputs(model, batch)
    assert torch.equal((logits[batch.mask] > 0), batch.label[batch.mask] > 0.5)
    centre_class = torch.gather(batch.scene_class, 1, heads.centre_idx)
    assert (heads.scene[..., :3].argmax(-1) == centre_class).float().mean() > 0.9
    assert torch.equal(heads.item > 0, batch.acting_labels > 0.5)
    # The heads are saved and loaded with the network; scoring never runs them.
    back, _ = load_checkpoint(save_checkpoint(tmp_path / "aux.pt", model))
    plain = AffordanceNet(ModelConfig.from_dict(SMALL.to_dict())).eval()
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith("semantic_")})
    with torch.no_grad():
        assert back.config.semantic_aux and torch.allclose(batch_loss(back.eval(), batch, 1.0)[1], logits)
        assert torch.allclose(batch_loss(plain, batch, 1.0)[1], logits) and float(placement) < 0.2
