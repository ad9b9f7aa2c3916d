"""RealSense-like recordings of a simulated box, for testing the camera path end to end.

A real D4xx cloud differs from the simulator's in ways the conditioning must survive: depth noise
that grows with the square of the distance, flying pixels at depth edges (here: random points
pulled along their rays), invalid pixels (NaN in an organized cloud), and points outside the box.
``sensor_cloud`` adds those to a simulated capture and returns it in the camera's optical frame.

``render_box_scene`` ray-casts an open box with blocks in it (exact, known geometry: floor at z = 0,
wall tops at the box height, block tops at their heights) without the simulator, for recordings
whose clouds tests check against that geometry.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pack_msgs_py.box import BoxSpec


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


# --- an analytic box scene: known geometry, for recordings whose clouds can be checked exactly ------


class PinholeLike(Protocol):
    """Pinhole intrinsics in librealsense's convention (e.g. pack_perception.realsense_bag.Intrinsics)."""

    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float


@dataclass(frozen=True)
class Block:
    """An axis-aligned block standing on the box floor (box frame): centre (x, y), size (m), rgb."""

    center_xy: tuple[float, float]
    size: tuple[float, float, float]
    color: tuple[int, int, int] = (200, 40, 40)

    @property
    def top(self) -> float:
        return self.size[2]


@dataclass(frozen=True)
class BoxCapture:
    """A ray-cast view of the box scene, as a CaptureLike (what ``sensor_images`` takes)."""

    color: np.ndarray  # (H, W, 3) uint8
    xyz_box: np.ndarray  # (H, W, 3) hit points in the box frame
    valid: np.ndarray  # (H, W) a surface was hit
    box_from_optical: np.ndarray


TABLE_RGB = (96, 96, 104)


def box_scene_blocks(box: BoxSpec, items: Sequence[Block]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(low corner, high corner, rgb) of every solid in the scene: table, box floor, four walls, items."""
    hx, hy, w, fl, hz = box.half_x, box.half_y, box.wall, box.floor, box.inner_z
    card = np.rint(np.asarray(box.color) * 255).astype(np.uint8)
    solids = [
        ((-2.0, -2.0, -fl - 0.05), (2.0, 2.0, -fl), np.array(TABLE_RGB, np.uint8)),
        ((-hx - w, -hy - w, -fl), (hx + w, hy + w, 0.0), card),
        ((hx, -hy - w, -fl), (hx + w, hy + w, hz), card),
        ((-hx - w, -hy - w, -fl), (-hx, hy + w, hz), card),
        ((-hx, hy, -fl), (hx, hy + w, hz), card),
        ((-hx, -hy - w, -fl), (hx, -hy, hz), card),
    ]
    for it in items:
        (cx, cy), (sx, sy, sz) = it.center_xy, it.size
        solids.append(
            ((cx - sx / 2, cy - sy / 2, 0.0), (cx + sx / 2, cy + sy / 2, sz), np.array(it.color, np.uint8))
        )
    return [(np.array(lo, float), np.array(hi, float), rgb) for lo, hi, rgb in solids]


def render_box_scene(
    box: BoxSpec, items: Sequence[Block], intrinsics: PinholeLike, box_from_optical: np.ndarray
) -> BoxCapture:
    """Ray-cast the open box (floor, walls, table below, blocks inside) through a pinhole camera:
    ``intrinsics`` in librealsense's convention (a pixel's integer index is its centre; a distortion
    model, if any, is not applied); ``box_from_optical``: the camera's optical frame in the box frame.
    Exact geometry, so tests can check a cloud against it."""
    w, h = int(intrinsics.width), int(intrinsics.height)
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays = np.stack([(u - intrinsics.ppx) / intrinsics.fx, (v - intrinsics.ppy) / intrinsics.fy,
                     np.ones_like(u)], axis=-1).reshape(-1, 3)  # fmt: skip
    d = rays @ box_from_optical[:3, :3].T  # optical z = 1 along every ray, so t is the optical depth
    o = box_from_optical[:3, 3]
    best = np.full(len(d), np.inf)
    rgb = np.zeros((len(d), 3), np.uint8)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        for lo, hi, colour in box_scene_blocks(box, items):
            t1, t2 = (lo - o) * inv, (hi - o) * inv
            near = np.nanmax(np.minimum(t1, t2), axis=1)
            far = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (far >= near) & (near > 0) & (near < best)
            best[hit], rgb[hit] = near[hit], colour
    valid = np.isfinite(best)
    xyz = np.where(valid[:, None], o + d * np.where(valid, best, 0.0)[:, None], np.nan)
    return BoxCapture(rgb.reshape(h, w, 3), xyz.reshape(h, w, 3), valid.reshape(h, w), box_from_optical)


def box_scene_frames(
    box: BoxSpec,
    items: Sequence[Block],
    depth_intrinsics: PinholeLike,
    color_intrinsics: PinholeLike,
    box_from_depth: np.ndarray,
    depth_from_color: np.ndarray | None = None,
    frames: int = 2,
    seed: int = 0,
    noise: SensorNoise | None = None,
    depth_units: float = 0.001,
    start_ns: int = 1_700_000_000_000_000_000,
    period_ns: int = 33_333_333,
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(timestamp ns, Z16 depth, RGB8 colour) frames of the box scene as a RealSense would stream them:
    depth from the depth camera with sensor noise (fresh each frame, seeded), colour rendered from
    the colour camera (``depth_from_color``: its pose in the depth camera frame) with colour noise.
    What ``write_sdk_recording`` / ``write_realsense_bag`` take."""
    noise = noise or SensorNoise()
    rng = np.random.default_rng(seed)
    depth_view = render_box_scene(box, items, depth_intrinsics, box_from_depth)
    pose = np.eye(4) if depth_from_color is None else np.asarray(depth_from_color, float)
    colour_view = render_box_scene(box, items, color_intrinsics, box_from_depth @ pose).color
    out = []
    for k in range(frames):
        depth, _ = sensor_images(depth_view, noise, rng, depth_units)
        jitter = rng.normal(0.0, noise.colour_std, colour_view.shape)
        colour = np.clip(np.rint(colour_view + jitter), 0, 255).astype(np.uint8)
        out.append((start_ns + k * period_ns, depth, colour))
    return out
