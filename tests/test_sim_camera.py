"""The top-down camera through SAPIEN's real renderer (lavapipe on CPU): the partial 6D scene cloud."""

from __future__ import annotations

import numpy as np
import pytest

from pack_sim.assets.catalogue import get_item
from pack_sim.camera import box_window, crop_to_box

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


def test_a_windowed_capture_renders_the_full_frames_box_pixels(sim):
    """observe(full_frame=False) renders only the window that can see the box's inside: every pixel
    the full frame's cloud could use is in it, and the cloud picks the same pixels."""
    sim.reset(seed=4, items=["bleach_cleanser", "cracker_box", "apple", "banana"])
    full = sim.observe(seed=2)
    part = sim.observe(seed=2, full_frame=False)
    (u0, v0), (h, w) = part.frame.origin, part.frame.valid.shape
    assert h * w < 0.8 * full.frame.valid.size
    used = crop_to_box(full.frame, sim.view)
    assert used[v0 : v0 + h, u0 : u0 + w].sum() == used.sum() == crop_to_box(part.frame, sim.view).sum()
    np.testing.assert_array_equal(part.cloud.instance, full.cloud.instance)
    np.testing.assert_allclose(part.cloud.xyz, full.cloud.xyz, atol=1e-4)
    assert np.mean(part.cloud.rgb == full.cloud.rgb) > 0.999


def test_a_cloud_without_instances_skips_the_segmentation_picture(sim):
    sim.reset(seed=0, items=["cracker_box", "apple"])
    with_ids = sim.observe(seed=1)
    without = sim.observe(seed=1, instances=False)
    assert without.frame.entity_ids is None and without.cloud.instance is None
    np.testing.assert_array_equal(without.cloud.xyz, with_ids.cloud.xyz)
    np.testing.assert_array_equal(without.cloud.rgb, with_ids.cloud.rgb)


def test_box_window_is_the_floor_for_an_empty_box_and_grows_with_tall_items(sim):
    sim.reset(seed=0, items=[])
    sim.view.mirror(sim.world)
    u0, v0, u1, v1 = box_window(sim.camera.config, sim.view)
    c = sim.camera.config
    half = c.fx * sim.world.box.half_x / c.height_above_floor  # the inner floor's half width in pixels
    assert abs((u1 - u0) - 2 * half) < 12 and abs((v1 - v0) - 2 * half) < 12
    sim.reset(seed=0, items=["bleach_cleanser"])
    sim.view.mirror(sim.world)
    t0, s0, t1, s1 = box_window(sim.camera.config, sim.view)
    assert t1 - t0 > u1 - u0 or s1 - s0 > v1 - v0


def test_the_trimmed_shader_renders_the_default_shaders_pictures_bit_for_bit(sim):
    """The camera renders with SAPIEN's default shader less the pictures nobody reads."""
    import sapien

    from pack_sim.camera import TopDownCamera, look_down_pose
    from pack_sim.camera_shader import camera_shader_dir

    assert camera_shader_dir() != sapien.render.get_camera_shader_dir()  # the edits applied
    assert "Segmentation" in sim.camera.camera.get_picture_names()
    sim.reset(seed=2, items=["cracker_box", "apple", "chips_can", "banana"])
    sim.view.mirror(sim.world)
    c = sim.camera.config
    default = TopDownCamera.__new__(TopDownCamera)  # the same camera, made with the default shader
    default.world, default.config, default._windows = sim.view, c, {}
    default.camera = sim.view.scene.add_camera("default_shader_camera", c.width, c.height, 1.0, c.near, c.far)
    default.camera.set_perspective_parameters(c.near, c.far, c.fx, c.fy, *c.principal_point, 0.0)
    default.camera.set_entity_pose(look_down_pose(c.x, c.y, c.height_above_floor))
    try:
        ours, theirs = sim.camera.capture(), default.capture()
        assert len(sim.camera.camera.get_picture_names()) < len(default.camera.get_picture_names())
        for name in ("color", "xyz_box", "valid", "entity_ids"):
            np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name), err_msg=name)
    finally:
        sim.view.scene.remove_entity(default.camera.entity)
