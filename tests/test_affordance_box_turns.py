"""The box-symmetry average (box_turns): the turned views' logits averaged, so a turned box scores alike."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pack_affordance.inference.box_fit import quarter_turn
from pack_affordance.inference.predictor import AffordancePredictor, dense_affordance
from pack_affordance.inference.scoring import ScoringConfig
from pack_affordance.network.checkpoint import shipped_checkpoint
from pack_msgs_py.box import BoxSpec

YAWS = (0.0, math.pi / 2)


@pytest.fixture(scope="module")
def developed():
    return AffordancePredictor(shipped_checkpoint("developed"), threads=2)


@pytest.fixture(scope="module")
def camera_scene(sim):
    """A real camera cloud of a box with two items on one side (not symmetric) and an item cloud."""
    sim.reset(7, ["cracker_box", "apple"], "semantic")
    cloud = sim.observe(seed=7, instances=False).cloud
    item = sim.item_cloud("pudding_box", 10000)
    return cloud.xyz, cloud.rgb, item.xyz, item.rgb


def half_turned(xyz: np.ndarray) -> np.ndarray:
    return quarter_turn(xyz, 2)


def logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p.astype(np.float64), 1e-12, 1 - 1e-12)
    return np.log(p / (1 - p))


def test_quarter_turns_are_exact_and_turn_counterclockwise():
    pts = torch.tensor([[0.1, 0.02, 0.3], [-0.05, 0.2, 0.0]])
    np.testing.assert_allclose(quarter_turn(pts, 1), [[-0.02, 0.1, 0.3], [-0.2, -0.05, 0.0]])
    assert torch.equal(quarter_turn(pts, 2), torch.stack([-pts[:, 0], -pts[:, 1], pts[:, 2]], -1))
    assert torch.equal(quarter_turn(quarter_turn(pts, 3), 1), pts)
    np.testing.assert_array_equal(quarter_turn(pts.numpy(), 3), quarter_turn(pts, 3).numpy())


def test_two_turns_average_the_logits_of_the_scene_and_of_the_scene_turned(developed, camera_scene):
    sx, srgb, ix, irgb = camera_scene
    model = developed.model
    plain = dense_affordance(model, sx, srgb, ix, irgb, YAWS, seed=3)
    turned = dense_affordance(
        model, half_turned(sx), srgb, ix, irgb, tuple(y + math.pi for y in YAWS), seed=3
    )
    both = dense_affordance(model, sx, srgb, ix, irgb, YAWS, seed=3, box_turns=2)
    # the queries are the same points: farthest point sampling sees the same distances turned
    np.testing.assert_array_equal(plain.query_index, turned.query_index)
    np.testing.assert_array_equal(both.query_index, plain.query_index)
    expected = (logit(plain.query_scores) + logit(turned.query_scores)) / 2
    np.testing.assert_allclose(logit(both.query_scores), expected, atol=2e-4)
    # the network alone does not answer both views alike: the average is not a no-op
    assert np.abs(logit(plain.query_scores) - logit(turned.query_scores)).max() > 0.1


def test_with_two_turns_a_half_turned_box_gets_the_same_heatmap(developed, camera_scene):
    sx, srgb, ix, irgb = camera_scene
    model = developed.model
    turned_yaws = tuple(y + math.pi for y in YAWS)
    for turns, same in ((1, False), (2, True)):
        a = dense_affordance(model, sx, srgb, ix, irgb, YAWS, seed=5, box_turns=turns)
        b = dense_affordance(model, half_turned(sx), srgb, ix, irgb, turned_yaws, seed=5, box_turns=turns)
        close = np.allclose(a.scores, b.scores, atol=1e-4)
        assert close == same, f"box_turns {turns}: max difference {np.abs(a.scores - b.scores).max():.4f}"
    assert a.best_index == b.best_index


def test_four_turns_need_a_square_box_and_other_counts_are_refused(developed, camera_scene):
    sx, srgb, ix, irgb = camera_scene
    oblong = BoxSpec(inner_x=0.4, inner_y=0.3)
    with pytest.raises(ValueError, match="box_turns must be one of"):
        dense_affordance(developed.model, sx, srgb, ix, irgb, YAWS, box_turns=3)
    with pytest.raises(ValueError, match="box_turns must be one of"):
        AffordancePredictor(shipped_checkpoint("developed"), box_turns=0)
    with pytest.raises(ValueError, match="needs a square box"):
        developed.predict(sx, srgb, ix, irgb, YAWS, box=oblong, box_turns=4)
    with pytest.raises(ValueError, match="needs a square box"):
        ScoringConfig(box=oblong, box_turns=4)
    with pytest.raises(ValueError, match="box_turns must be one of"):
        ScoringConfig(box_turns=8)
    four = developed.predict(sx, srgb, ix, irgb, YAWS, box=BoxSpec(), box_turns=4)
    assert four.scores.shape == (len(sx),) and 0.0 <= four.scores.min() and four.scores.max() <= 1.0
