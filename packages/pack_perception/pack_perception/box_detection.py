"""Finding the box frame in a camera cloud: the floor plane and the rectangle of the wall tops.

For a camera looking down into an open carton, the dominant plane facing the camera is the table
or the box floor (they are parallel, a floor's thickness apart); the wall tops form a rectangle of
the box's outer size at the wall height above it. So: fit that plane (RANSAC), take the points at
rim height, fit their minimum-area rectangle, and check its size against the configured box. The
box frame's origin is the rectangle's centre on the inner floor, z up, x along the wall edge
closest to the camera's x axis (a box's frame is only defined up to its symmetry).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pack_msgs_py.box import BoxSpec
from pack_perception.conditioning import ConditioningError


@dataclass(frozen=True)
class BoxDetection:
    box_from_sensor: np.ndarray  # (4, 4)
    rim_size: tuple[float, float]  # fitted outer size (m), x then y
    rim_points: int
    floor_offset: float  # inner floor above the fitted plane (m)


def fit_plane(
    xyz: np.ndarray, axis: np.ndarray, rng: np.random.Generator, iterations: int = 300, tol: float = 0.004
) -> tuple[np.ndarray, float]:
    """RANSAC plane n.p + d = 0 with most inliers among planes within 35 deg of ``axis``; n . axis > 0.

    Not Open3D's ``segment_plane``: at the same 300 hypotheses it took 2-4x this time on box
    detection's 20k sample (68 vs 20 ms, scripts/bench_conditioning.py); only its early stop
    (probability < 1: about 70 hypotheses here) is faster (1.0-2.1x), and it then lands farther
    from the true floor (0.056 deg, 0.57 mm against 0.016 deg, 0.13 mm). It has no constraint on
    the normal either.
    """
    best_n, best_d, best_count = None, 0.0, -1
    cos_limit = np.cos(np.radians(35.0))
    for _ in range(iterations):
        a, b, c = xyz[rng.choice(len(xyz), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n = n / norm
        if n @ axis < 0:
            n = -n
        if n @ axis < cos_limit:
            continue
        d = -n @ a
        count = int((np.abs(xyz @ n + d) < tol).sum())
        if count > best_count:
            best_n, best_d, best_count = n, d, count
    if best_n is None:
        raise ConditioningError("no plane facing the camera found (is the camera looking down at the box?)")
    inliers = xyz[np.abs(xyz @ best_n + best_d) < tol]  # least-squares refit on the inliers
    centre = inliers.mean(axis=0)
    n = np.linalg.svd(inliers - centre, full_matrices=False)[2][2]
    n = n if n @ axis > 0 else -n
    return n, float(-n @ centre)


def min_area_rectangle(xy: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
    """(centre, angle of the first side (rad), (side along angle, other side)) of the smallest
    rectangle around 2D points (rotating calipers over the convex hull's edges). Open3D's
    ``get_minimal_oriented_bounding_box`` (of the points on a 1 mm slab) finds the same sides in
    12x the time (20 vs 1.7 ms for 10k wall-top points, scripts/bench_conditioning.py)."""
    from scipy.spatial import ConvexHull

    hull = xy[ConvexHull(xy).vertices]
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))
    best = None
    for a in angles:
        c, s = np.cos(a), np.sin(a)
        rot = hull @ np.array([[c, -s], [s, c]])  # coordinates along (c, s) and (-s, c)
        lo, hi = rot.min(axis=0), rot.max(axis=0)
        area = float(np.prod(hi - lo))
        if best is None or area < best[0]:
            mid = (lo + hi) / 2
            centre = np.array([mid[0] * c - mid[1] * s, mid[0] * s + mid[1] * c])
            best = (area, centre, float(a), (float(hi[0] - lo[0]), float(hi[1] - lo[1])))
    assert best is not None
    return best[1], best[2], best[3]


def detect_box_frame(
    xyz_sensor: np.ndarray,
    box: BoxSpec,
    size_tolerance: float = 0.03,
    seed: int = 0,
) -> BoxDetection:
    """The box frame in a sensor-frame cloud of an open carton seen from above (optical frame:
    the camera looks along +z). Raises ConditioningError naming what was not found."""
    box_x, box_y, box_height, wall = box.inner_x, box.inner_y, box.inner_z, box.wall
    pts = np.asarray(xyz_sensor, np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 1000:
        raise ConditioningError(f"box detection needs at least 1000 finite points, got {len(pts)}")
    rng = np.random.default_rng(seed)
    sample = pts[rng.choice(len(pts), min(len(pts), 20000), replace=False)]
    up, d = fit_plane(sample, np.array([0.0, 0.0, -1.0]), rng)  # facing the camera: normal towards it
    height = pts @ up + d
    # Plane axes: u along the sensor's x projected into the plane, v = up x u.
    u = np.array([1.0, 0.0, 0.0]) - up * up[0]
    u /= np.linalg.norm(u)
    v = np.cross(up, u)
    rim = pts[np.abs(height - (box_height + wall)) < 0.015]  # on the floor or on the table
    if len(rim) < 50:
        raise ConditioningError(
            f"no wall tops found {box_height:.2f} m above the floor plane ({len(rim)} points at rim height): "
            "check box.inner_z, or configure the camera pose instead"
        )
    xy = np.column_stack([rim @ u, rim @ v])
    centre, angle, size = min_area_rectangle(xy)
    outer = (box_x + 2 * wall, box_y + 2 * wall)
    if angle > np.pi / 4:  # make the first side the one closest to u (the sensor's x)
        angle, size = angle - np.pi / 2, (size[1], size[0])
    fits = [abs(size[0] - outer[0]) < size_tolerance and abs(size[1] - outer[1]) < size_tolerance]
    if box_x != box_y:
        fits.append(abs(size[0] - outer[1]) < size_tolerance and abs(size[1] - outer[0]) < size_tolerance)
        if not fits[0] and fits[1]:
            angle, size = angle + np.pi / 2, (size[1], size[0])
    if not any(fits):
        raise ConditioningError(
            f"the wall tops form a {size[0]:.3f} x {size[1]:.3f} m rectangle, not the configured box's "
            f"{outer[0]:.3f} x {outer[1]:.3f} m outer size: is the whole box in view? "
            "check box.inner_x / box.inner_y"
        )
    ex = np.cos(angle) * u + np.sin(angle) * v
    ey = np.cross(up, ex)
    # Inner floor height: the lowest well-populated level inside the walls.
    rel = pts - (centre[0] * u + centre[1] * v - d * up)
    inside = (np.abs(rel @ ex) < box_x / 2 - 0.02) & (np.abs(rel @ ey) < box_y / 2 - 0.02)
    floor = float(np.percentile(height[inside], 5)) if inside.sum() > 100 else wall
    origin = centre[0] * u + centre[1] * v - d * up + floor * up
    sensor_from_box = np.eye(4)
    sensor_from_box[:3, 0], sensor_from_box[:3, 1], sensor_from_box[:3, 2] = ex, ey, up
    sensor_from_box[:3, 3] = origin
    return BoxDetection(np.linalg.inv(sensor_from_box), (size[0], size[1]), len(rim), floor)


def pose_parameters(box_from_sensor: np.ndarray) -> tuple[list[float], list[float]]:
    """(camera_position, camera_rpy_deg) of a box_from_sensor transform, as camera_node takes them."""
    from scipy.spatial.transform import Rotation

    rpy = Rotation.from_matrix(box_from_sensor[:3, :3]).as_euler("xyz", degrees=True)
    return [round(float(v), 4) for v in box_from_sensor[:3, 3]], [round(float(v), 2) for v in rpy]
