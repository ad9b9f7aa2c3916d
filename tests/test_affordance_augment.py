"""Camera augmentation: noise along the viewing rays, missing depth, colour changes; all seeded."""

from __future__ import annotations

import numpy as np

from pack_affordance.training.augment import AugmentConfig, colour_jitter, depth_noise, kept_points


def floor_cloud(n: int = 4000) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.c_[rng.uniform(-0.2, 0.2, (n, 2)), np.zeros(n)].astype(np.float32)


def test_depth_noise_moves_points_along_the_camera_rays():
    cfg = AugmentConfig(depth_noise=0.004)
    xyz = floor_cloud()
    noisy = depth_noise(xyz, cfg, np.random.default_rng(1))
    camera = np.array([0, 0, cfg.camera_height])
    ray, move = xyz - camera, noisy - xyz
    cross = np.linalg.norm(np.cross(ray / np.linalg.norm(ray, axis=1, keepdims=True), move), axis=1)
    assert cross.max() < 1e-6  # no sideways motion
    along = (move * ray).sum(1) / np.linalg.norm(ray, axis=1)
    assert 0.0038 < along.std() < 0.005  # the configured 4 mm at 0.75 m, growing as depth^2 off-axis
    assert np.array_equal(noisy, depth_noise(xyz, cfg, np.random.default_rng(1)))


def test_holes_and_dropout_remove_some_points_only():
    cfg = AugmentConfig(holes=3, hole_radius=0.03, drop_fraction=0.1)
    xyz = floor_cloud()
    fractions = [kept_points(xyz, cfg, np.random.default_rng(s)).mean() for s in range(20)]
    assert min(fractions) > 0.8 and max(fractions) <= 1.0 and np.std(fractions) > 0


def test_colour_jitter_stays_in_range_and_near_the_original():
    cfg = AugmentConfig()
    rgb = np.random.default_rng(2).integers(0, 256, (3000, 3)).astype(np.uint8)
    out = colour_jitter(rgb, cfg, np.random.default_rng(3))
    assert out.dtype == np.uint8 and out.shape == rgb.shape
    ratio = out.astype(float).mean(0) / rgb.astype(float).mean(0)
    bound = (1 + cfg.brightness) * (1 + cfg.channel_gain)
    assert (ratio < bound + 0.02).all() and (
        ratio > (1 - cfg.brightness) * (1 - cfg.channel_gain) - 0.02
    ).all()
    assert not np.array_equal(out, rgb)
