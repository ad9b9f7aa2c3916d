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
