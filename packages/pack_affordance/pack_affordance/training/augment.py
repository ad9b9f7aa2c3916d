"""Training-time perturbations that make a simulator-trained model hold up on a real depth camera.

All act on numpy arrays in the box frame and draw from the caller's Generator (deterministic).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pack_affordance.inference.box_fit import check_box_turns
from pack_msgs_py.box import DEFAULT_BOX
from pack_msgs_py.sensing import CAMERA_HEIGHT


@dataclass(frozen=True)
class AugmentConfig:
    enabled: bool = True
    depth_noise: float = 0.002  # metres, std of noise along the viewing ray at 0.75 m (grows as depth^2)
    camera_height: float = CAMERA_HEIGHT  # camera above the box floor, for the viewing rays
    holes: int = 3  # at most this many patches of missing depth per scene
    hole_radius: float = 0.02
    drop_fraction: float = 0.1  # at most this share of points dropped at random
    brightness: float = 0.15  # scene-wide colour gain in [1 - b, 1 + b]
    channel_gain: float = 0.05  # per-channel gain in [1 - g, 1 + g] (white balance)
    colour_noise: float = 3.0  # per-point colour std, in 0-255 units
    # Each scene turned onto the box by a random half (2) or quarter (4, square box) turn, the
    # trials with it: the same placement problems seen turned (box_fit.BOX_TURNS); 1 = never.
    box_turns: int = 1

    def __post_init__(self) -> None:
        # against the box the data is packed in: pack_sim generates every scene in the default
        # BoxSpec, so a quarter turn is refused the day that box stops being square
        check_box_turns(self.box_turns, DEFAULT_BOX)

    def to_dict(self) -> dict:
        return asdict(self)


def depth_noise(xyz: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Move points along the ray from a camera above the box centre by noise ~ depth^2 (stereo-like)."""
    camera = np.array([0.0, 0.0, cfg.camera_height])
    ray = xyz - camera
    depth = np.linalg.norm(ray, axis=1, keepdims=True)
    sigma = cfg.depth_noise * (depth / cfg.camera_height) ** 2
    return (xyz + ray / np.maximum(depth, 1e-6) * rng.normal(size=depth.shape) * sigma).astype(np.float32)


def kept_points(xyz: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Mask of points that survive random holes (missing depth patches) and random drop-out."""
    keep = rng.random(len(xyz)) >= rng.uniform(0, cfg.drop_fraction)
    for _ in range(rng.integers(0, cfg.holes + 1)):
        centre = xyz[rng.integers(len(xyz)), :2]
        keep &= np.linalg.norm(xyz[:, :2] - centre, axis=1) > rng.uniform(0.3, 1.0) * cfg.hole_radius
    return keep


def colour_jitter(rgb: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Scene-wide brightness, per-channel gain and per-point noise; uint8 in, uint8 out."""
    gain = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness) * rng.uniform(
        1 - cfg.channel_gain, 1 + cfg.channel_gain, size=3
    )
    out = rgb.astype(np.float32) * gain + rng.normal(scale=cfg.colour_noise, size=rgb.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
