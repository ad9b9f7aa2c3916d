"""The top-down camera through SAPIEN's real renderer (lavapipe on CPU): the partial 6D scene cloud."""

from __future__ import annotations

import numpy as np
import pytest

from pack_sim.assets.catalogue import get_item

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def observed(sim):
    sim.reset(seed=0, items=["cracker_box", "apple", "chips_can"])
    return sim.observe(seed=0)


def test_cloud_has_requested_count_and_finite_values(sim, observed):
    cloud = observed.cloud
    assert len(cloud) == sim.n_points == 10000
    assert cloud.xyz.dtype == np.float32 and cloud.rgb.dtype == np.uint8
    assert np.isfinite(cloud.xyz).all()
    b = sim.world.box
    assert (np.abs(cloud.xyz[:, 0]) < b.half_x).all() and (np.abs(cloud.xyz[:, 1]) < b.half_y).all()


def test_points_on_items_are_higher_than_the_floor(sim, observed):
    cloud = observed.cloud
    floor = cloud.instance == "floor"
    assert floor.sum() > 1000
    assert np.abs(cloud.xyz[floor, 2]).max() < 2e-3
    for state in sim.item_states():
        on_item = cloud.instance == state["instance"]
        assert on_item.sum() > 50, state["instance"]
        top = cloud.xyz[on_item, 2].max()
        assert top == pytest.approx(get_item(state["name"]).height, abs=5e-3)
        assert np.median(cloud.xyz[on_item, 2]) > 0.02


def test_colours_are_plausible(observed):
    cloud = observed.cloud
    rgb = cloud.rgb.astype(int)
    assert rgb.std(axis=0).min() > 15  # not a grey render
    floor = rgb[cloud.instance == "floor"]
    r, g, b = np.median(floor, axis=0)
    assert r > g > b  # cardboard brown
    apple = rgb[np.char.startswith(cloud.instance.astype(str), "apple")]
    assert np.median(apple[:, 0] - apple[:, 1]) > 60  # red


def test_optical_frame_cloud_matches_the_camera_pose(sim, observed):
    cloud = observed.cloud
    optical = cloud.xyz_optical
    # Looking straight down from 0.75 m: depth (optical z) = camera height - point height.
    np.testing.assert_allclose(
        optical[:, 2], sim.camera.config.height_above_floor - cloud.xyz[:, 2], atol=1e-4
    )
    np.testing.assert_allclose(optical[:, 0], cloud.xyz[:, 0], atol=1e-4)  # image right = box +x
    np.testing.assert_allclose(optical[:, 1], -cloud.xyz[:, 1], atol=1e-4)  # image down = box -y


def test_cloud_downsampling_is_seeded(sim, observed):
    again = sim.observe(seed=0).cloud
    np.testing.assert_array_equal(again.xyz, observed.cloud.xyz)
    other = sim.observe(seed=1).cloud
    assert not np.array_equal(other.xyz, observed.cloud.xyz)


def test_the_camera_sees_items_placed_after_a_reset(sim):
    sim.reset(seed=0, items=["cracker_box"])
    before = set(sim.observe().cloud.instance)
    outcome = sim.place("apple", 0.12, 0.12)
    after = sim.observe().cloud
    new = set(after.instance) - before
    assert outcome.stable and new == {"apple#1"}
    apple = after.xyz[after.instance == "apple#1"]
    np.testing.assert_allclose(np.median(apple[:, :2], axis=0), outcome.final_position[:2], atol=0.01)
    sim.reset(seed=0, items=["sugar_box"])  # a reset empties the view as well
    assert "apple#1" not in set(sim.observe().cloud.instance)
