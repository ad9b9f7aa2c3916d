"""Placement trials in real SAPIEN physics: containment, stacking, tipping, exact restores."""

from __future__ import annotations

import numpy as np
import pytest

from pack_msgs_py.box import PositionOutsideBoxError
from pack_sim.assets.catalogue import UnknownItemError
from pack_sim.assets.variants import VARIANTS_PER_FAMILY, variant_name
from pack_sim.scene_generation import drop_item
from pack_sim.trial import run_trial
from pack_sim.world import PackingWorld


def test_item_dropped_at_centre_rests_inside_on_the_floor(world):
    out = run_trial(world, "sugar_box", 0.0, 0.0)
    assert out.stable and out.at_rest and out.inside_box and not out.start_penetration
    assert out.support == "floor"
    assert abs(out.final_position[2]) < 2e-3 and out.drift_xy < 5e-3
    assert not world.items  # the trial left the world as it was


def test_item_dropped_over_a_stackable_box_rests_on_it(world):
    base, _ = drop_item(world, "cracker_box", -0.05, 0.0, 0.0)
    out = run_trial(world, "sugar_box", -0.05, 0.0)
    assert out.stable and out.support == base.instance
    assert out.final_position[2] == pytest.approx(0.060, abs=2e-3)  # on the cracker box's top face


def test_sphere_on_flat_floor_is_stable(world):
    out = run_trial(world, "orange", 0.08, -0.05)
    assert out.stable and out.support == "floor" and out.rotation_change_deg < 5


@pytest.mark.parametrize("family", ["lemon", "kiwi"])
def test_fruit_lying_on_its_side_rests_where_it_is_dropped_in_every_variant(world, family):
    """Lemons and kiwis used to roll onto a facet of their hull (up to 38 degrees) anywhere on an
    empty floor, so half the lemon variants could not be placed stably at all."""
    names = [family, *(variant_name(family, k) for k in range(VARIANTS_PER_FAMILY))]
    for k, name in enumerate(names):
        spec = world.library.spec(name)
        assert spec.size[1] == spec.size[2]  # the cross-section stays round
        out = run_trial(world, name, 0.02 * (k % 3 - 1), -0.03, yaw=(k % 2) * np.pi / 2)
        assert out.stable and out.rotation_change_deg < 5 and out.drift_xy < 5e-3, (name, out)


def test_tall_bottle_on_the_edge_of_an_item_tips_and_is_unstable(world):
    drop_item(world, "cracker_box", -0.1, 0.0, 0.0)  # top face spans x in [-0.179, -0.021]
    out = run_trial(world, "bleach_cleanser", -0.025, 0.0)
    assert not out.stable
    assert out.rotation_change_deg > 10


def test_trials_restore_the_world_exactly_and_are_independent(world):
    drop_item(world, "cracker_box", -0.1, -0.08, 0.0)
    drop_item(world, "apple", 0.1, 0.1, 0.0)
    before = world.save_state()
    alone = run_trial(world, "pear", 0.05, -0.05)
    run_trial(world, "bleach_cleanser", -0.02, -0.08)  # tips over, touches the box
    run_trial(world, "orange", 0.1, 0.1)
    again = run_trial(world, "pear", 0.05, -0.05)
    assert world.save_state() == before
    assert again == alone


def test_keep_leaves_the_item_in_place(world):
    out = run_trial(world, "plum", 0.1, 0.1, keep=True)
    assert out.stable and len(world.items) == 1
    placed = next(iter(world.items.values()))
    np.testing.assert_allclose(placed.position, out.final_position, atol=1e-6)


def test_bad_trial_input_gets_clear_errors(world):
    with pytest.raises(PositionOutsideBoxError, match=r"outside the box"):
        run_trial(world, "apple", 0.35, 0.0)
    with pytest.raises(PositionOutsideBoxError):
        run_trial(world, "apple", float("nan"), 0.0)
    with pytest.raises(UnknownItemError, match="durian"):
        run_trial(world, "durian", 0.0, 0.0)
    assert not world.items


def test_a_drop_that_lands_at_once_stops_soon_after_it_has_rested_for_hold_time(world):
    """Rest is checked on a sliding window (every few steps), not on windows aligned to the drop:
    an item that lands within a few steps is done a few steps after hold_time (0.15 s), not at the
    end of a second aligned window (0.30 s)."""
    out = run_trial(world, "sugar_box", 0.0, 0.0)
    assert out.at_rest and out.stable
    assert 0.15 < out.sim_time < 0.22


def test_footprint_height_is_the_highest_ray_under_the_footprint(world):
    drop_item(world, "cracker_box", -0.1, 0.0, 0.0)
    drop_item(world, "apple", 0.1, 0.1, 0.0)
    rng = np.random.default_rng(0)
    size = world.library.spec("sugar_box").size
    for _ in range(20):
        x, y = rng.uniform(-0.08, 0.08, 2)  # the footprint stays inside the walls
        yaw = float(rng.uniform(0, np.pi))
        hx, hy = size[0] / 2, size[1] / 2
        u, v = np.meshgrid(
            np.linspace(-hx, hx, max(3, int(np.ceil(2 * hx / 0.01)) + 1)),
            np.linspace(-hy, hy, max(3, int(np.ceil(2 * hy / 0.01)) + 1)),
        )
        px, py = x + np.cos(yaw) * u - np.sin(yaw) * v, y + np.sin(yaw) * u + np.cos(yaw) * v
        rays = [world.surface_height(float(a), float(b)) for a, b in zip(px.ravel(), py.ravel())]
        assert world.footprint_height(size, x, y, yaw) == max(rays, key=lambda h: h[0])


def test_a_physics_only_world_simulates_exactly_what_a_visual_one_does():
    """PackingSim's physics world has no render system and no visual meshes; PhysX never sees them."""
    outcomes = []
    for visual in (True, False):
        w = PackingWorld(visual=visual)
        drop_item(w, "cracker_box", -0.1, -0.08, 0.0)
        drop_item(w, "apple", 0.1, 0.1, 0.0)
        outcomes.append([run_trial(w, "bleach_cleanser", -0.02, -0.08), run_trial(w, "pear", 0.05, -0.05)])
    assert outcomes[0] == outcomes[1]
