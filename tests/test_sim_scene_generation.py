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


def test_corner_edge_drops_straddle_the_rules_corner_tolerance(world):
    """corner_edge proposals (empty boxes only) put each wall gap uniformly over [0, 2 x tolerance]:
    drops on both sides of the rule's edge, so the data labels where the corner stops."""
    from pack_sim.datagen.proposals import applicable_kinds, propose
    from pack_sim.geometry import footprint_half_extents, in_corner
    from pack_sim.plausibility import RuleConfig
    from pack_sim.scene_generation import ScenePlanner

    tol = RuleConfig().corner_tolerance
    planner = ScenePlanner(world, np.random.default_rng(0))
    spec = world.library.spec("cracker_box")
    assert "corner_edge" in applicable_kinds(planner, spec)
    rng = np.random.default_rng(1)
    drops = [propose("corner_edge", planner, spec, rng) for _ in range(400)]
    box = world.box
    gaps = []
    for x, y, yaw in drops:
        hx, hy = footprint_half_extents(spec.size, yaw)
        gaps.append((box.half_x - abs(x) - hx, box.half_y - abs(y) - hy))
    gaps = np.array(gaps)
    assert gaps.min() >= 0.0 and gaps.max() <= 2 * tol + 1e-9
    inside = np.mean([in_corner((x, y), spec.size, yaw, box, tol) for x, y, yaw in drops])
    assert 0.15 < inside < 0.35  # a quarter in the corner, the rest just off it
    assert {np.sign(x) for x, _, _ in drops} == {-1.0, 1.0} and len({yaw for *_, yaw in drops}) == 2
    generate_scene(world, seed=0, items=["sugar_box"])
    assert "corner_edge" not in applicable_kinds(ScenePlanner(world, np.random.default_rng(0)), spec)


def test_proposals_snap_to_points_that_keep_the_footprint_inside_the_walls():
    """A corner aim snapped to the nearest cloud point must not put the footprint into a wall
    (the item would flip over): among the points that keep it inside, the nearest."""
    from pack_msgs_py.box import BoxSpec
    from pack_sim.datagen.proposals import WALL_CLEARANCE, nearest_point

    box = BoxSpec()
    xs = np.linspace(-0.2, 0.2, 161)  # a 2.5 mm floor grid, as a camera cloud's
    xyz = np.stack(np.meshgrid(xs, xs), -1).reshape(-1, 2)
    xyz = np.concatenate([xyz, np.zeros((len(xyz), 1))], 1)
    hx = hy = 0.0502
    aim = (0.1497, -0.1497)  # 0.1 mm from both walls, 0.3 mm from the grid point (0.15, -0.15) outward
    free = xyz[nearest_point(xyz, *aim)]
    kept = xyz[nearest_point(xyz, *aim, keep_inside=(hx, hy, box))]
    assert box.half_x - abs(free[0]) - hx < -1e-4  # the plain snap goes into the wall
    assert box.half_x - abs(kept[0]) - hx >= WALL_CLEARANCE - 1e-9
    assert box.half_y - abs(kept[1]) - hy >= WALL_CLEARANCE - 1e-9
    assert np.hypot(*(kept[:2] - aim)) < 0.005
