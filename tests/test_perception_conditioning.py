"""Camera-cloud conditioning: sensor frame -> box frame, crop, outliers, exact point count."""

from __future__ import annotations

import numpy as np
import pytest

from pack_perception.conditioning import (
    DEFAULT_CAMERA_POSITION,
    DEFAULT_CAMERA_RPY_DEG,
    ConditioningConfig,
    ConditioningError,
    condition_cloud,
    crop_to_box,
    pose_matrix,
    remove_statistical_outliers,
)


def _box_points(n: int, rng: np.random.Generator) -> np.ndarray:
    """Floor points and the top of a 'box' item inside the 0.4 m carton, box frame."""
    floor = np.column_stack([rng.uniform(-0.19, 0.19, (n, 2)), np.zeros(n)])
    item = np.column_stack([rng.uniform(0.0, 0.1, (n // 4, 2)), np.full(n // 4, 0.08)])
    return np.vstack([floor, item])


def _to_sensor(box_xyz: np.ndarray, box_from_sensor: np.ndarray) -> np.ndarray:
    inv = np.linalg.inv(box_from_sensor)
    return box_xyz @ inv[:3, :3].T + inv[:3, 3]


def test_default_camera_pose_looks_straight_down_from_0_75_m() -> None:
    m = pose_matrix(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG)
    np.testing.assert_allclose(m[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    np.testing.assert_allclose(m[:3, 3], [0, 0, 0.75])
    # The optical axis (z forward) points down the box's -z.
    np.testing.assert_allclose(m[:3, :3] @ [0, 0, 1], [0, 0, -1], atol=1e-12)


def test_conditioning_recovers_box_frame_points_from_a_tilted_camera() -> None:
    rng = np.random.default_rng(0)
    box_xyz = _box_points(4000, rng)
    pose = pose_matrix((0.05, -0.1, 0.7), (170.0, 8.0, 30.0))
    sensor = _to_sensor(box_xyz, pose)
    out = condition_cloud(sensor, None, pose, ConditioningConfig(n_points=1000, outlier_neighbors=0))
    assert out.xyz.shape == (1000, 3) and out.xyz.dtype == np.float32 and out.rgb is None
    # Every output point is one of the box-frame input points.
    d = np.linalg.norm(out.xyz[:, None, :] - box_xyz[None, :, :], axis=2).min(axis=1)
    assert d.max() < 1e-5


def test_crop_drops_table_walls_and_nans_and_keeps_colours_aligned() -> None:
    rng = np.random.default_rng(1)
    inside = _box_points(3000, rng)
    table = np.column_stack([rng.uniform(0.25, 0.4, (2000, 2)), np.full(2000, -0.005)])
    wall = np.column_stack([np.full(500, 0.199), rng.uniform(-0.2, 0.2, 500), rng.uniform(0, 0.3, 500)])
    box_xyz = np.vstack([inside, table, wall])
    rgb = np.zeros((len(box_xyz), 3), np.uint8)
    rgb[: len(inside)] = (10, 200, 30)  # only the box contents are green
    pose = pose_matrix(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG)
    sensor = _to_sensor(box_xyz, pose)
    sensor[::50] = np.nan
    out = condition_cloud(sensor, rgb, pose, ConditioningConfig(n_points=2000, outlier_neighbors=0))
    assert out.stats["received"] == len(box_xyz) and out.stats["finite"] < len(box_xyz)
    assert out.stats["in_box"] <= len(inside)
    assert (out.rgb == (10, 200, 30)).all()
    assert np.abs(out.xyz[:, :2]).max() < 0.2 - 0.005 + 1e-6


def test_flying_pixels_are_removed_as_statistical_outliers() -> None:
    rng = np.random.default_rng(2)
    dense = _box_points(3000, rng)
    flying = np.column_stack([rng.uniform(-0.15, 0.15, (40, 2)), rng.uniform(0.25, 0.5, 40)])
    mask = remove_statistical_outliers(np.vstack([dense, flying]), neighbors=16, std_ratio=2.0)
    assert not mask[len(dense) :].any()
    assert mask[: len(dense)].mean() > 0.97


def test_output_has_exactly_n_points_and_is_deterministic_from_the_seed() -> None:
    rng = np.random.default_rng(3)
    sensor = _to_sensor(_box_points(500, rng), pose_matrix(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG))
    pose = pose_matrix(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG)
    cfg = ConditioningConfig(n_points=2000, seed=5)
    a, b = condition_cloud(sensor, None, pose, cfg), condition_cloud(sensor, None, pose, cfg)
    assert len(a.xyz) == 2000  # fewer points than asked: resampled with repeats
    np.testing.assert_array_equal(a.xyz, b.xyz)


def test_a_cloud_with_nothing_in_the_box_names_the_likely_cause() -> None:
    pose = pose_matrix(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG)
    far = np.random.default_rng(4).uniform(2.0, 3.0, (1000, 3))
    with pytest.raises(ConditioningError, match="camera-to-box transform"):
        condition_cloud(far, None, pose, ConditioningConfig())
    with pytest.raises(ConditioningError, match="shape"):
        condition_cloud(np.zeros((10, 2)), None, pose, ConditioningConfig())


def _outlier_mask_by_definition(xyz: np.ndarray, k: int, std_ratio: float) -> np.ndarray:
    """Brute force: mean distance to the k nearest other points <= mean + std_ratio * population std."""
    d = np.linalg.norm(xyz[:, None, :] - xyz[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)  # the point itself is not its neighbour; its copies are
    mean = np.sort(d, axis=1)[:, :k].mean(axis=1)
    return mean <= mean.mean() + std_ratio * mean.std()


@pytest.mark.parametrize(
    ("n", "k", "std_ratio", "seed"), [(600, 16, 2.0, 0), (600, 4, 1.0, 1), (300, 1, 0.5, 2), (40, 8, 1.0, 42)]
)
def test_open3d_outlier_mask_is_the_plain_definition(n: int, k: int, std_ratio: float, seed: int) -> None:
    # Varying density, so that points lie near the bound. Open3D's own parameters would get the
    # k = 1 cloud wrong (it counts the point itself) and the 40-point one (its std divides by N - 1).
    rng = np.random.default_rng(seed)
    xyz = rng.normal(0.0, 0.05, (n, 3)) * rng.uniform(0.3, 3.0, (n, 1))
    mask = remove_statistical_outliers(xyz, k, std_ratio)
    np.testing.assert_array_equal(mask, _outlier_mask_by_definition(xyz, k, std_ratio))
    assert 0 < mask.sum() < n


def test_coincident_points_are_kept_as_the_definition_says() -> None:
    # Open3D's filter alone drops points whose neighbours all coincide with them (mean distance 0).
    rng = np.random.default_rng(7)
    xyz = rng.normal(0.0, 0.05, (500, 3))
    xyz[:20] = xyz[0]  # 20 copies: every copy's 16 nearest others are copies
    mask = remove_statistical_outliers(xyz, 16, 2.0)
    np.testing.assert_array_equal(mask, _outlier_mask_by_definition(xyz, 16, 2.0))
    assert mask[:20].all()


@pytest.mark.parametrize("colour_dtype", [np.uint8, np.uint16, np.float32, None])
def test_open3d_crop_is_the_plain_crop(colour_dtype) -> None:
    rng = np.random.default_rng(8)
    pose = pose_matrix((0.02, -0.01, 0.72), (175.0, 4.0, 20.0))
    sensor = _to_sensor(rng.uniform((-0.3, -0.3, -0.05), (0.3, 0.3, 0.7), (5000, 3)), pose)
    sensor[::7, rng.integers(0, 3)] = np.nan
    sensor[::11, 2] = np.inf
    rgb = None if colour_dtype is None else rng.integers(0, 256, sensor.shape).astype(colour_dtype)
    cfg = ConditioningConfig()
    pts, colours, n_finite = crop_to_box(sensor, rgb, pose, cfg)

    finite = np.isfinite(sensor).all(axis=1)
    box = sensor[finite] @ pose[:3, :3].T + pose[:3, 3]
    inside = (
        (np.abs(box[:, 0]) < 0.2 - cfg.wall_margin)
        & (np.abs(box[:, 1]) < 0.2 - cfg.wall_margin)
        & (box[:, 2] > -cfg.below_floor)
        & (box[:, 2] < cfg.box.inner_z + cfg.max_above_rim)
    )
    assert n_finite == finite.sum() and len(pts) == inside.sum() > 100
    np.testing.assert_allclose(pts, box[inside], rtol=0, atol=1e-12)
    if rgb is None:
        assert colours is None
    else:
        assert colours.dtype == rgb.dtype
        np.testing.assert_array_equal(colours, rgb[finite][inside])
    # Walls thicker than half the box leave nothing inside (Open3D would swap the bounds).
    empty, _, _ = crop_to_box(sensor, rgb, pose, ConditioningConfig(wall_margin=0.25))
    assert empty.shape == (0, 3)
