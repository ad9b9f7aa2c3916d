"""Turning a raw camera cloud into the scene cloud the model expects (ROS-free).

The model was trained on simulated clouds: box frame (origin at the centre of the inner floor, z
up), only points inside the inner walls, a fixed point count. A real camera gives points in its
optical frame, with the table, the box walls, flying pixels and NaNs. ``condition_cloud`` closes
that gap: transform into the box frame, crop to the box, drop statistical outliers, downsample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation


class ConditioningError(ValueError):
    """A cloud could not be conditioned (nothing inside the box, bad shapes); the message says why."""


@dataclass(frozen=True)
class ConditioningConfig:
    """The box's inner size and the filter settings (defaults: the simulated carton)."""

    box_x: float = 0.4
    box_y: float = 0.4
    box_height: float = 0.3
    wall_margin: float = 0.005  # drop points this close to the inner walls (the walls themselves)
    below_floor: float = 0.01  # keep points down to this far below the floor (depth noise)
    max_above_rim: float = 0.3  # and up to this far above the rim (stacked items)
    outlier_neighbors: int = 16  # statistical outlier removal; 0 = off
    outlier_std: float = 2.0
    n_points: int = 10000  # exactly this many points out (seeded sampling; repeats if fewer)
    min_points: int = 100  # fewer points inside the box than this is an error
    seed: int = 0

    def __post_init__(self) -> None:
        if min(self.box_x, self.box_y, self.box_height) <= 0:
            raise ValueError("box dimensions must be positive")
        if self.n_points < 1 or self.min_points < 1 or self.outlier_neighbors < 0 or self.outlier_std <= 0:
            raise ValueError("n_points and min_points must be >= 1, outlier settings non-negative")


@dataclass
class ConditionedCloud:
    xyz: np.ndarray  # (n_points, 3) float32, box frame
    rgb: np.ndarray | None  # (n_points, 3) uint8
    stats: dict[str, int] = field(default_factory=dict)  # points left after each stage


def pose_matrix(position: tuple[float, float, float], rpy_deg: tuple[float, float, float]) -> np.ndarray:
    """4x4 transform from a position and roll/pitch/yaw in degrees (fixed axes x, y, z, as ROS's RPY)."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("xyz", rpy_deg, degrees=True).as_matrix()
    m[:3, 3] = position
    return m


DEFAULT_CAMERA_POSITION = (0.0, 0.0, 0.75)
"""The simulated camera: 0.75 m above the box floor centre, looking straight down ..."""
DEFAULT_CAMERA_RPY_DEG = (180.0, 0.0, 0.0)
"""... with image right along box +x (optical x = box x, y = -box y, z = -box z)."""


def remove_statistical_outliers(xyz: np.ndarray, neighbors: int, std_ratio: float) -> np.ndarray:
    """Mask of points whose mean distance to their neighbours is within mean + std_ratio * std."""
    if neighbors <= 0 or len(xyz) <= neighbors:
        return np.ones(len(xyz), bool)
    dist, _ = cKDTree(xyz).query(xyz, k=neighbors + 1)
    mean = dist[:, 1:].mean(axis=1)
    return mean <= mean.mean() + std_ratio * mean.std()


def condition_cloud(
    xyz: np.ndarray, rgb: np.ndarray | None, box_from_sensor: np.ndarray, config: ConditioningConfig
) -> ConditionedCloud:
    """Sensor-frame points (finite or not) -> exactly ``config.n_points`` box-frame points in the box."""
    pts = np.asarray(xyz, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ConditioningError(f"xyz must have shape (N, 3), got {pts.shape}")
    colours = None if rgb is None else np.asarray(rgb)
    if colours is not None and colours.shape != pts.shape:
        raise ConditioningError(f"rgb shape {colours.shape} does not match xyz {pts.shape}")
    stats = {"received": len(pts)}
    finite = np.isfinite(pts).all(axis=1)
    pts = pts[finite] @ box_from_sensor[:3, :3].T + box_from_sensor[:3, 3]
    colours = colours[finite] if colours is not None else None
    stats["finite"] = len(pts)

    c = config
    hx, hy = c.box_x / 2 - c.wall_margin, c.box_y / 2 - c.wall_margin
    inside = (
        (np.abs(pts[:, 0]) < hx)
        & (np.abs(pts[:, 1]) < hy)
        & (pts[:, 2] > -c.below_floor)
        & (pts[:, 2] < c.box_height + c.max_above_rim)
    )
    pts, colours = pts[inside], (colours[inside] if colours is not None else None)
    stats["in_box"] = len(pts)
    if len(pts) < c.min_points:
        raise ConditioningError(
            f"only {len(pts)} of {stats['received']} points lie inside the box "
            f"(min_points {c.min_points}): check the camera-to-box transform and the box size"
        )

    rng = np.random.default_rng(c.seed)
    if len(pts) > 3 * c.n_points:  # outlier removal on a uniform pre-sample keeps its cost bounded
        keep = np.sort(rng.choice(len(pts), 3 * c.n_points, replace=False))
        pts, colours = pts[keep], (colours[keep] if colours is not None else None)
    mask = remove_statistical_outliers(pts, c.outlier_neighbors, c.outlier_std)
    pts, colours = pts[mask], (colours[mask] if colours is not None else None)
    stats["inliers"] = len(pts)

    pick = rng.choice(len(pts), c.n_points, replace=len(pts) < c.n_points)
    return ConditionedCloud(
        pts[pick].astype(np.float32), colours[pick].astype(np.uint8) if colours is not None else None, stats
    )
