"""RealSense-like recordings of a simulated box, for testing the camera path end to end.

A real D4xx cloud differs from the simulator's in ways the conditioning must survive: depth noise
that grows with the square of the distance, flying pixels at depth edges (here: random points
pulled along their rays), invalid pixels (NaN in an organized cloud), and points outside the box.
``sensor_cloud`` adds those to a simulated capture and returns it in the camera's optical frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class CaptureLike(Protocol):
    """What a pack_sim CameraFrame offers (kept structural: no simulator import needed here)."""

    color: np.ndarray
    xyz_box: np.ndarray
    valid: np.ndarray
    box_from_optical: np.ndarray


@dataclass(frozen=True)
class SensorNoise:
    depth_std_at_1m: float = 0.003  # D4xx RMS depth error is roughly 0.3 % of the distance squared
    flying_fraction: float = 0.005  # share of pixels pulled along their ray (edge artefacts)
    invalid_fraction: float = 0.02  # share of pixels with no depth (NaN)
    colour_std: float = 4.0  # per-pixel colour noise, 0-255 units


def sensor_cloud(
    frame: CaptureLike, noise: SensorNoise, rng: np.random.Generator, organized: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(xyz float32 (N, 3) in the optical frame, rgb uint8 (N, 3)); NaN rows only if ``organized``."""
    optical_from_box = np.linalg.inv(frame.box_from_optical)
    xyz = (
        frame.xyz_box.reshape(-1, 3).astype(np.float64) @ optical_from_box[:3, :3].T + optical_from_box[:3, 3]
    )
    rgb = frame.color.reshape(-1, 3).astype(np.float64)
    valid = frame.valid.reshape(-1).copy()
    n = len(xyz)
    depth = xyz[:, 2:3]
    scale = 1.0 + rng.normal(0.0, noise.depth_std_at_1m, (n, 1)) * depth  # along the ray: sigma ~ z^2
    flying = rng.random(n) < noise.flying_fraction
    scale[flying, 0] *= rng.uniform(0.85, 1.15, int(flying.sum()))
    xyz = xyz * scale
    valid &= rng.random(n) >= noise.invalid_fraction
    rgb = np.clip(np.rint(rgb + rng.normal(0.0, noise.colour_std, rgb.shape)), 0, 255).astype(np.uint8)
    xyz = xyz.astype(np.float32)
    if organized:
        xyz[~valid] = np.nan
        return xyz, rgb
    return xyz[valid], rgb[valid]


def sensor_images(
    frame: CaptureLike, noise: SensorNoise, rng: np.random.Generator, depth_units: float = 0.001
) -> tuple[np.ndarray, np.ndarray]:
    """(Z16 depth (H, W) uint16 in ``depth_units``, 0 = no depth; colour (H, W, 3) uint8): the
    capture as a RealSense depth + colour pair from one viewpoint (colour aligned to depth)."""
    h, w = frame.valid.shape
    xyz, rgb = sensor_cloud(frame, noise, rng, organized=True)
    z = xyz[:, 2].reshape(h, w)
    depth = np.where(np.isfinite(z) & (z > 0), np.rint(z / depth_units), 0).astype(np.uint16)
    return depth, rgb.reshape(h, w, 3)


def pixel_index_intrinsics(k: np.ndarray) -> np.ndarray:
    """The simulator's intrinsics (principal point in continuous image coordinates, pixel centres at
    +0.5) in librealsense's convention (a pixel's integer index is its centre)."""
    out = np.array(k, np.float64)
    out[0, 2] -= 0.5
    out[1, 2] -= 0.5
    return out
