"""Turning a raw camera cloud into the scene cloud the model expects (ROS-free).

The model was trained on simulated clouds: box frame (origin at the centre of the inner floor, z
up), only points inside the inner walls, a fixed point count. A real camera gives points in its
optical frame, with the table, the box walls, flying pixels and NaNs. ``condition_cloud`` closes
that gap: transform into the box frame, crop to the box, drop statistical outliers, downsample.

Open3D does the crop and the outlier filter, with the old numpy/scipy results (the same points
and masks; coordinates within 1e-15 m) in less time. On a 640 x 480 cloud (30 % NaN) and its 30k
outlier pre-sample, scripts/bench_conditioning.py measured (2 shared cores) the crop at 2x numpy's
speed on a quiet machine and 5-7x under load (numpy's matrix product waited on OpenBLAS threads),
the filter at 1.8-2.3x scipy cKDTree's on one thread and 2.2-2.8x on two, condition_cloud as a
whole at 1.7-3.8x. Open3D runs on its default threads (all cores); a process can cap them with
``open3d.utility.set_max_threads``. The seeded sampling stays numpy: Open3D's
``random_down_sample`` takes a ratio and draws from its own global generator, so it can give
neither exactly ``n_points`` (with repeats) nor the draws of ``config.seed``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from pack_msgs_py.box import DEFAULT_BOX, BoxSpec
from pack_msgs_py.sensing import CAMERA_HEIGHT, SCENE_POINTS


@contextmanager
def open3d_quietly() -> Iterator[ModuleType]:
    """The open3d module (imported on first use: it takes most of a second), its console output
    silenced below errors while the block runs."""
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        yield o3d


class ConditioningError(ValueError):
    """A cloud could not be conditioned (nothing inside the box, bad shapes); the message says why."""


@dataclass(frozen=True)
class ConditioningConfig:
    """The box (the cell's BoxSpec) and the filter settings."""

    box: BoxSpec = DEFAULT_BOX
    wall_margin: float = 0.005  # drop points this close to the inner walls (the walls themselves)
    below_floor: float = 0.01  # keep points down to this far below the floor (depth noise)
    max_above_rim: float = 0.3  # and up to this far above the rim (stacked items)
    outlier_neighbors: int = 16  # statistical outlier removal; 0 = off
    outlier_std: float = 2.0
    n_points: int = SCENE_POINTS  # exactly this many points out (seeded sampling; repeats if fewer)
    min_points: int = 100  # fewer points inside the box than this is an error
    seed: int = 0

    def __post_init__(self) -> None:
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


DEFAULT_CAMERA_POSITION = (0.0, 0.0, CAMERA_HEIGHT)
"""The simulated camera: 0.75 m above the box floor centre, looking straight down ..."""
DEFAULT_CAMERA_RPY_DEG = (180.0, 0.0, 0.0)
"""... with image right along box +x (optical x = box x, y = -box y, z = -box z)."""


def remove_statistical_outliers(xyz: np.ndarray, neighbors: int, std_ratio: float) -> np.ndarray:
    """Mask of the (finite) points whose mean distance to their ``neighbors`` nearest other points
    is at most mean + std_ratio * std of those means over the cloud (population std).

    Open3D's ``remove_statistical_outlier`` computes it, with its parameters matched to this
    definition: Open3D counts the point itself among ``nb_neighbors`` (so ``neighbors + 1``: its
    zero distance scales every mean alike) and divides the std by N - 1 (so ``std_ratio`` times
    sqrt((N - 1) / N)); its bound is strict, ours inclusive, which only a point on the bound to the
    last bit tells apart. It also drops any point whose neighbours all coincide with it (mean
    distance 0) and leaves those out of the statistics, which no parameter undoes: that needs
    ``neighbors + 1`` copies of one point, all of them dropped, so this checks the dropped points
    for such copies and computes the mask with scipy's cKDTree then.
    """
    n = len(xyz)
    if neighbors <= 0 or n <= neighbors:
        return np.ones(n, bool)
    pts = np.ascontiguousarray(xyz, np.float64)
    with open3d_quietly() as o3d:
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        _, kept = cloud.remove_statistical_outlier(neighbors + 1, std_ratio * np.sqrt((n - 1) / n))
    mask = np.zeros(n, bool)
    mask[np.asarray(kept, np.intp)] = True
    dropped = pts[~mask]
    if len(dropped) > neighbors and np.unique(dropped, axis=0, return_counts=True)[1].max() > neighbors:
        return _statistical_inliers_kdtree(pts, neighbors, std_ratio)
    return mask


def _statistical_inliers_kdtree(xyz: np.ndarray, neighbors: int, std_ratio: float) -> np.ndarray:
    """remove_statistical_outliers' definition, computed with scipy (the code before Open3D)."""
    dist, _ = cKDTree(xyz).query(xyz, k=neighbors + 1)
    mean = dist[:, 1:].mean(axis=1)
    return mean <= mean.mean() + std_ratio * mean.std()


def crop_to_box(
    xyz: np.ndarray, rgb: np.ndarray | None, box_from_sensor: np.ndarray, config: ConditioningConfig
) -> tuple[np.ndarray, np.ndarray | None, int]:
    """(the finite points inside the box's inner walls, in the box frame, float64; their colours,
    in rgb's dtype; how many of the points were finite): condition_cloud's first stage.

    Open3D's ``remove_non_finite_points``, ``transform`` and ``crop`` do it, colours riding along
    as doubles (exact for 8- and 16-bit or float32 colours). Its bounds are inclusive where numpy's
    comparisons were strict: only a point exactly on one is kept now, not before.
    """
    rgb = None if rgb is None else np.asarray(rgb)
    c = config
    hx, hy = c.box.half_x - c.wall_margin, c.box.half_y - c.wall_margin
    lo, hi = np.array([-hx, -hy, -c.below_floor]), np.array([hx, hy, c.box.inner_z + c.max_above_rim])
    with open3d_quietly() as o3d:
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz, np.float64)))
        if rgb is not None:
            cloud.colors = o3d.utility.Vector3dVector(np.asarray(rgb, np.float64))
        cloud = cloud.remove_non_finite_points()
        n_finite = len(cloud.points)
        if (lo < hi).all():  # Open3D would swap inverted bounds: then nothing is inside
            cloud = cloud.transform(box_from_sensor).crop(o3d.geometry.AxisAlignedBoundingBox(lo, hi))
        else:
            cloud = o3d.geometry.PointCloud()
        pts = np.array(cloud.points).reshape(-1, 3)
        colours = np.array(cloud.colors).reshape(-1, 3).astype(rgb.dtype) if rgb is not None else None
    return pts, colours, n_finite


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
    pts, colours, stats["finite"] = crop_to_box(pts, colours, box_from_sensor, config)
    stats["in_box"] = len(pts)
    c = config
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
