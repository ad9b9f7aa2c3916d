"""Placements the box's walls allow: the item's footprint (from its cloud) inside the inner walls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pack_affordance.inference.box_fit import footprint_extent, inside_walls
from pack_affordance.inference.defaults import WALL_MARGIN
from pack_affordance.inference.predictor import AffordancePredictor, dense_affordance
from pack_affordance.network.checkpoint import shipped_checkpoint
from pack_msgs_py.box import BoxSpec

BOX = BoxSpec()  # 0.4 x 0.4 m inside


def brick(x: float, y: float, z: float, n: int = 2000, seed: int = 0) -> np.ndarray:
    """Points on and in a brick x by y by z (m), origin at its bottom centre, corners included."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform([-x / 2, -y / 2, 0.0], [x / 2, y / 2, z], (n, 3))
    corners = np.array([[sx * x / 2, sy * y / 2, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    return np.concatenate([pts, corners]).astype(np.float32)


def test_the_footprint_turns_with_the_yaw():
    item = brick(0.1, 0.2, 0.05)
    assert footprint_extent(item, 0.0) == pytest.approx((-0.05, 0.05, -0.1, 0.1), abs=1e-6)
    assert footprint_extent(item, math.pi / 2) == pytest.approx((-0.1, 0.1, -0.05, 0.05), abs=1e-6)


def test_a_footprint_touching_the_wall_fits_and_one_past_it_does_not():
    item = brick(0.1, 0.2, 0.05)
    points = np.array([[0.15, 0.0, 0.0], [0.151, 0.0, 0.0], [0.0, 0.1, 0.0], [-0.15, -0.1, 0.0]])
    allowed = inside_walls(points, item, (0.0, math.pi / 2), BOX)
    # yaw 0: 5 cm to either side in x, 10 cm in y; turned, the other way round
    assert allowed[0].tolist() == [True, False, True, True]
    assert allowed[1].tolist() == [False, False, True, False]
    assert not inside_walls(points, item, (0.0,), BOX, margin=0.01)[0, 0]  # 1 cm inside the walls


def test_the_heatmap_scores_zero_where_no_yaw_fits_and_is_unchanged_elsewhere():
    rng = np.random.default_rng(3)
    scene = np.column_stack([rng.uniform(-0.2, 0.2, (4000, 2)), np.zeros(4000)]).astype(np.float32)
    scene_rgb = rng.integers(0, 256, (4000, 3), dtype=np.uint8)
    item = brick(0.08, 0.16, 0.05, seed=4)
    item_rgb = rng.integers(0, 256, (len(item), 3), dtype=np.uint8)
    yaws = (0.0, math.pi / 2)
    predictor = AffordancePredictor(shipped_checkpoint("developed"), threads=2)
    free = predictor.predict(scene, scene_rgb, item, item_rgb, yaws, seed=1)
    boxed = predictor.predict(scene, scene_rgb, item, item_rgb, yaws, seed=1, box=BOX)
    allowed = inside_walls(scene, item, yaws, BOX, WALL_MARGIN)
    per_yaw = np.where(allowed, 1.0, 0.0) * np.where(np.arange(2)[:, None] == free.yaw_index, free.scores, -1)
    assert (boxed.scores[~allowed.any(0)] == 0).all()
    both = allowed.all(0)  # where every yaw fits, nothing changes
    np.testing.assert_array_equal(boxed.scores[both], free.scores[both])
    assert (boxed.scores >= per_yaw.max(0) - 1e-7).all()  # the best allowed yaw at least
    best = boxed.best_index
    assert allowed[boxed.yaw_index[best], best]
    for c in boxed.candidates(5):
        x0, x1, y0, y1 = footprint_extent(item, c.yaw)
        inner = 0.2 - WALL_MARGIN  # the footprint keeps the margin from every wall
        assert -inner <= c.x + x0 and c.x + x1 <= inner and -inner <= c.y + y0 and c.y + y1 <= inner
    flush = predictor.predict(scene, scene_rgb, item, item_rgb, yaws, seed=1, box=BOX, wall_margin=0.0)
    np.testing.assert_array_equal(flush.scores > 0, inside_walls(scene, item, yaws, BOX).any(0))
    with pytest.raises(ValueError, match="allowed must be"):
        dense_affordance(predictor.model, scene, scene_rgb, item, item_rgb, yaws, allowed=allowed[:1])
