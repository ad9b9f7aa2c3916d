"""Locating catalogue items in the scene cloud by their model clouds (pack_perception.item_registration).

Synthetic scenes: a 4 mm grid of floor points over the 0.4 x 0.4 m box where no item covers it,
plus what a camera straight above sees of each placed item, plus 1 mm Gaussian noise (about 11,000
points). The item's scene points come from another sample of its surface (6,000 points, seed 1)
than the 4,000-point model (seed 0), so a registration cannot match a point with itself. Rendered
scenes: PackingSim's camera cloud (10,000 points); the ground truth from ``sim.item_states()``.

Measured (one core of a 2.6 GHz Xeon, CPU time, best of 5, another job running beside it):
synthetic scene, ``register_item`` from 1.5-2 cm and 15-20 degrees off: within 0.9 mm (xy), 0.2 mm
(z) and 0.3 degrees (box yaw) in 6-8 iterations, 10-45 ms (chips can 10, apple 22, cracker box 40:
its 1,300 visible points); ``search_item`` with no pose: 30-90 ms per item, within 1 mm. Rendered
scene (cracker box, apple, chips can), 2 cm and 15 degrees off: cracker box within 0.8 mm and 0.1
degrees, apple 2.2 mm (the camera sees its side), can 0.2 mm; ``search_item`` within 2.1 mm, 20-90
ms. Over 20 random rendered scenes (seeds 10-29, 67 items) ``search_item`` took 41 ms median, 113 ms
at most; of 134 registrations from 2 cm and 15 degrees off, one missed 5 mm / 3 degrees: a sugar
box partly hidden by the chips can beside it (4 mm, 5 degrees). Geometry alone cannot tell two
similar fruit apart (a search took a peach for a lemon).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pack_perception.item_registration import (
    MIN_Z,
    ItemPose,
    Registration,
    explained,
    place,
    register_item,
    search_item,
    visibility_cell,
    visible_from_above,
)

MODEL_POINTS = 4000
ITEMS = ("cracker_box", "apple", "chips_can")


@pytest.fixture(scope="module")
def models() -> dict[str, np.ndarray]:
    """The model clouds (canonical resting pose, bottom centre at the origin) and scene samples."""
    from pack_sim.assets.item_cloud import item_cloud
    from pack_sim.assets.item_library import ItemLibrary

    library = ItemLibrary()
    out = {name: item_cloud(name, MODEL_POINTS, seed=0, library=library).xyz for name in ITEMS}
    out.update({f"{name}/scene": item_cloud(name, 6000, seed=1, library=library).xyz for name in ITEMS})
    return out


def synthetic_scene(models: dict[str, np.ndarray], items: list[tuple[str, ItemPose]], seed: int = 0):
    """Floor grid where no item covers it, each item's top as seen from above, 1 mm noise."""
    g = np.arange(-0.198, 0.1981, 0.004)
    gx, gy = np.meshgrid(g, g)
    floor = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    parts, keep = [], np.ones(len(floor), dtype=bool)
    for name, pose in items:
        placed = place(models[f"{name}/scene"], pose)
        parts.append(placed[visible_from_above(placed)])
        covered, _ = cKDTree(placed[:, :2]).query(floor[:, :2], distance_upper_bound=0.003)
        keep &= ~np.isfinite(covered)
    scene = np.concatenate([floor[keep], *parts])
    return (scene + np.random.default_rng(seed).normal(0.0, 0.001, scene.shape)).astype(np.float32)


def yaw_error_deg(found: float, truth: float, period: float = math.pi) -> float:
    """Yaw difference modulo the item's symmetry (a box: a half turn)."""
    d = (found - truth) % period
    return math.degrees(min(d, period - d))


def xy_error(found: ItemPose, truth: ItemPose) -> float:
    return math.hypot(found.x - truth.x, found.y - truth.y)


CRACKER = ItemPose(0.06, -0.07, 0.0, 0.4)
APPLE = ItemPose(-0.12, 0.11, 0.0, 1.0)
CAN = ItemPose(-0.10, -0.12, 0.0, 0.3)


@pytest.fixture(scope="module")
def scene(models) -> np.ndarray:
    return synthetic_scene(models, [("cracker_box", CRACKER), ("apple", APPLE), ("chips_can", CAN)])


def test_model_clouds_have_their_bottom_centre_at_the_origin(models) -> None:
    """The frame place() assumes: pack_sim's item clouds in the resting pose, bottom centre at 0."""
    from pack_sim.assets.catalogue import get_item

    for name in ITEMS:
        xyz = models[name]
        lo, hi = xyz.min(axis=0), xyz.max(axis=0)
        assert lo[2] == pytest.approx(0.0, abs=1e-3)
        np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1.5e-3)
        np.testing.assert_allclose(hi - lo, get_item(name).size, atol=3e-3)


def test_place_is_the_pose_matrix(models) -> None:
    pose = ItemPose(0.05, -0.02, 0.03, 2.5)
    xyz = models["cracker_box"][:50]
    homogeneous = np.column_stack([xyz, np.ones(len(xyz))]) @ pose.matrix().T
    np.testing.assert_allclose(place(xyz, pose), homogeneous[:, :3], atol=1e-12)
    np.testing.assert_allclose(place(xyz, pose)[:, 2], xyz[:, 2] + 0.03, atol=1e-7)


def test_visible_points_are_the_top_whatever_the_yaw(models) -> None:
    xyz = models["cracker_box"]
    cell = visibility_cell(xyz)
    counts = []
    for yaw in (0.0, 0.7, 2.0):
        placed = place(xyz, ItemPose(0.0, 0.0, 0.0, yaw))
        seen = placed[visible_from_above(placed, cell)]
        counts.append(len(seen))
        assert seen[:, 2].min() > 0.045  # the top (60 mm) and its rim, never the bottom or low sides
        turned = seen[:, :2] @ np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        np.testing.assert_allclose(np.ptp(turned, axis=0), (0.158, 0.21), atol=0.008)  # the whole top
    assert max(counts) / min(counts) < 1.1
    apple = models["apple"]
    seen = apple[visible_from_above(apple, visibility_cell(apple))]
    assert seen[:, 2].min() > 0.036  # the upper half of the fruit
    assert np.ptp(seen[:, 0]) > 0.06  # most of its width


@pytest.mark.parametrize("name", ITEMS)
@pytest.mark.parametrize(
    ("dx", "dy", "dyaw_deg"), [(0.015, 0.01, 17.0), (-0.02, 0.0, -20.0), (0.0, -0.018, 15.0)]
)
def test_register_item_recovers_a_synthetic_pose(models, scene, name, dx, dy, dyaw_deg) -> None:
    truth = {"cracker_box": CRACKER, "apple": APPLE, "chips_can": CAN}[name]
    start = ItemPose(truth.x + dx, truth.y + dy, truth.z + 0.005, truth.yaw + math.radians(dyaw_deg))
    found = register_item(models[name], scene, start)
    assert xy_error(found.pose, truth) < 0.005
    assert abs(found.pose.z - truth.z) < 0.005
    if name == "cracker_box":  # a box looks the same after a half turn; a can and an apple at any yaw
        assert yaw_error_deg(found.pose.yaw, truth.yaw) < 3.0
    assert found.fitness > 0.95 and found.rmse < 0.005
    assert 0 < found.iterations < 40


def test_search_item_finds_two_items_one_after_the_other(models) -> None:
    cracker, apple = ItemPose(-0.08, 0.06, 0.0, 2.2), ItemPose(0.12, -0.1, 0.0, 0.0)
    cloud = synthetic_scene(models, [("cracker_box", cracker), ("apple", apple)], seed=3)
    box = search_item(models["cracker_box"], cloud)
    assert xy_error(box.pose, cracker) < 0.005 and abs(box.pose.z - cracker.z) < 0.005
    assert yaw_error_deg(box.pose.yaw, cracker.yaw) < 3.0
    # What the located box does not explain is where the apple must be.
    region = ~explained(cloud, [place(models["cracker_box"], box.pose)])
    left = cloud[region & (cloud[:, 2] > 0.01)]
    assert np.hypot(*(np.median(left[:, :2], axis=0) - (apple.x, apple.y))) < 0.01
    fruit = search_item(models["apple"], cloud, region=region)
    assert xy_error(fruit.pose, apple) < 0.005 and abs(fruit.pose.z - apple.z) < 0.005
    assert fruit.fitness > 0.95


def test_search_item_does_not_sink_a_box_into_an_empty_floor(models) -> None:
    """A box sunk by its height would lay its top on the floor, a perfect fit; z stays >= MIN_Z."""
    floor = synthetic_scene(models, [])
    found = search_item(models["cracker_box"], floor)
    assert found.pose.z >= MIN_Z
    assert found.fitness < 0.2
    held = register_item(models["cracker_box"], floor, ItemPose(0.0, 0.0, -0.06, 0.0))
    assert held.pose.z >= MIN_Z and held.fitness < 0.2


def test_explained_marks_the_points_near_a_placed_model(models, scene) -> None:
    placed = place(models["chips_can"], CAN)
    mask = explained(scene, [placed])
    on_can = np.hypot(scene[:, 0] - CAN.x, scene[:, 1] - CAN.y) < 0.03
    assert mask[on_can & (scene[:, 2] > 0.2)].all()
    assert not mask[np.hypot(scene[:, 0] - CAN.x, scene[:, 1] - CAN.y) > 0.06].any()
    assert not explained(scene, []).any()


def test_calls_are_deterministic(models, scene) -> None:
    start = ItemPose(CRACKER.x + 0.015, CRACKER.y, 0.005, CRACKER.yaw + 0.3)
    a = register_item(models["cracker_box"], scene, start)
    b = register_item(models["cracker_box"], scene, start, scene_tree=cKDTree(scene))
    assert a == b
    assert search_item(models["apple"], scene) == search_item(models["apple"], scene)


def test_a_search_takes_a_fraction_of_a_second(models, scene) -> None:
    """About 0.1 s here (see the module docstring); the bound only catches a regression by far."""
    assert isinstance(search_item(models["cracker_box"], scene), Registration)  # warm up
    best = math.inf
    for _ in range(3):
        t0 = time.process_time()
        search_item(models["cracker_box"], scene)
        best = min(best, time.process_time() - t0)
    assert best < 1.0


@pytest.fixture(scope="module")
def rendered(sim):
    """A rendered three-item scene (the camera test's), its ground truth and the sim's model clouds."""
    from pack_msgs_py.poses import wxyz_to_yaw

    sim.reset(seed=0, items=["cracker_box", "apple", "chips_can"])
    cloud = sim.observe(seed=0, instances=False).cloud.xyz
    truth = {
        s["name"]: ItemPose(*(float(v) for v in s["position"]), wxyz_to_yaw(s["quaternion_wxyz"]))
        for s in sim.item_states()
    }
    clouds = {name: sim.item_cloud(name, MODEL_POINTS).xyz for name in truth}
    return cloud, truth, clouds


@pytest.mark.render
@pytest.mark.parametrize("name", ["cracker_box", "apple"])
def test_register_item_locates_items_in_a_rendered_scene(rendered, name) -> None:
    cloud, truth, clouds = rendered
    assert len(cloud) == 10000
    pose = truth[name]
    tree = cKDTree(cloud)
    for dx, dy, dyaw in ((0.02, 0.0, 15.0), (-0.014, 0.014, -15.0)):
        start = ItemPose(pose.x + dx, pose.y + dy, pose.z + 0.005, pose.yaw + math.radians(dyaw))
        found = register_item(clouds[name], cloud, start, scene_tree=tree)
        assert xy_error(found.pose, pose) < 0.01
        assert abs(found.pose.z - pose.z) < 0.005
        if name == "cracker_box":
            assert yaw_error_deg(found.pose.yaw, pose.yaw) < 3.0
        assert found.fitness > 0.95


@pytest.mark.render
def test_search_item_locates_items_in_a_rendered_scene(rendered) -> None:
    cloud, truth, clouds = rendered
    region, placed = np.ones(len(cloud), dtype=bool), []
    for name in ("cracker_box", "chips_can", "apple"):  # the largest footprint first
        found = search_item(clouds[name], cloud, region=region)
        assert xy_error(found.pose, truth[name]) < 0.01, name
        assert abs(found.pose.z - truth[name].z) < 0.005, name
        assert found.fitness > 0.95, name
        placed.append(place(clouds[name], found.pose))
        region = ~explained(cloud, placed)
    assert region.mean() > 0.5  # the floor is left
    assert (cloud[region, 2] < 0.01).mean() > 0.99
