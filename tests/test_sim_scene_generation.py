"""Scene generation by the thesis 2.2 rules, in real physics, deterministic from the seed."""

from __future__ import annotations

import numpy as np
import pytest

from pack_sim.assets.catalogue import UnknownItemError
from pack_sim.scene_generation import generate_scene
from pack_sim.world import PackingWorld


def corner_distance(xy: np.ndarray, half: float = 0.2) -> float:
    return float(np.min(np.linalg.norm(np.abs(xy) - half, axis=-1)))


def by_instance(scene):
    return {p.instance: p for p in scene.placements if p.instance}


def test_same_seed_same_scene_in_a_fresh_world(world):
    a = generate_scene(world, seed=11)
    states_a = world.item_states()
    other = PackingWorld()
    generate_scene(other, seed=5)  # a different history must not matter
    b = generate_scene(other, seed=11)
    assert a.to_dict() == b.to_dict()
    assert states_a == other.item_states()


def test_first_item_goes_into_a_corner_and_stackable_items_first(world):
    scene = generate_scene(world, seed=0, items=["apple", "sugar_box", "pear"])
    first = scene.placements[0]
    assert first.name == "sugar_box" and first.rule == "corner"
    rest = np.array(first.rest_position[:2])
    assert corner_distance(rest) < 0.11  # its centre sits half a footprint from the corner
    assert scene.settled


def test_stackable_item_goes_on_top_of_the_same_item(world):
    scene = generate_scene(world, seed=1, items=["sugar_box", "sugar_box"])
    lower, upper = scene.placements
    assert upper.rule == "stack_same"
    assert upper.rest_position[2] == pytest.approx(0.038, abs=3e-3)
    assert np.linalg.norm(np.subtract(upper.rest_position[:2], lower.rest_position[:2])) < 0.01


def test_same_class_goes_near_and_other_class_far(world):
    scene = generate_scene(world, seed=2, items=["cracker_box", "apple", "chips_can"])
    cracker, apple, can = scene.placements  # all nonstackable after the stackable cracker box
    assert (apple.rule, can.rule) == ("far_from_other", "near_same")
    d_apple = np.linalg.norm(np.subtract(apple.rest_position[:2], cracker.rest_position[:2]))
    d_can = np.linalg.norm(np.subtract(can.rest_position[:2], cracker.rest_position[:2]))
    assert d_apple > 0.3  # across the box
    assert d_can < 0.16  # next to the other hard item
    assert d_can < np.linalg.norm(np.subtract(can.rest_position[:2], apple.rest_position[:2]))


def test_random_mode_and_sampled_item_counts(world):
    counts = []
    for seed in range(6):
        scene = generate_scene(world, seed=seed, mode="random")
        assert all(p.rule == "random" for p in scene.placements)
        counts.append(len(scene.placements))
    assert min(counts) >= 1 and max(counts) <= 5 and len(set(counts)) > 1


def test_unknown_scene_item_is_refused(world):
    with pytest.raises(UnknownItemError, match="durian"):
        generate_scene(world, seed=0, items=["apple", "durian"])
    with pytest.raises(ValueError, match="mode"):
        generate_scene(world, seed=0, mode="chaotic")
