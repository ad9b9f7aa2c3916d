#!/usr/bin/env python3
"""Benchmark of camera-cloud conditioning and box detection: numpy/scipy against Open3D, per step.

Builds RealSense-like 640 x 480 organised clouds of an open carton with items on its floor (ray
cast here, then made noisy by pack_perception.sim_recording.sensor_cloud: depth noise ~ z^2,
flying pixels, 30 % NaN pixels): one seen by the simulator's camera (fx 615, what the conditioning
gets) and one by a wider lens (fx 385, all four wall tops in view, what box detection needs). Then
times each step both ways, interleaved in the same run, at 1 and 2 Open3D threads, and checks that
the results agree:

    crop       finite points -> box frame -> inside the inner walls (condition_cloud's first stage):
               numpy (the old code) against Open3D's legacy PointCloud (what conditioning.py uses)
    outliers   statistical outlier removal (16 neighbours, 2 std) on the 30k pre-sample that
               condition_cloud feeds it: scipy cKDTree (the old code) against Open3D's
               remove_statistical_outlier with matched parameters (what conditioning.py uses),
               its tensor twin, its nns k-NN search with the statistics in numpy, and the
               legacy filter with its own parameters
    plane      RANSAC floor plane on box detection's 20k sample, 300 iterations, 4 mm: numpy
               fit_plane (kept) against segment_plane, at 300 iterations and with its early stop
    rectangle  minimum-area rectangle of the wall-top points: scipy hull + calipers (kept) against
               Open3D's minimal oriented bounding box
    e2e        condition_cloud / detect_box_frame as a whole

"ratio" is the reference's median time over this variant's (> 1: this variant is faster), from
this run. Figures, not a timed test: this machine is shared and noisy.

    .venv/bin/python scripts/bench_conditioning.py [--repeat 9] [--threads 1,2]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d
import scipy
from scipy.spatial import cKDTree

from pack_msgs_py.box import BoxSpec
from pack_perception import conditioning
from pack_perception.box_detection import detect_box_frame, fit_plane, min_area_rectangle
from pack_perception.conditioning import ConditioningConfig, condition_cloud, pose_matrix
from pack_perception.sim_recording import SensorNoise, sensor_cloud

# --- realistic inputs ---------------------------------------------------------------------------


@dataclass
class Capture:  # what sim_recording.sensor_cloud needs of a capture (its CaptureLike)
    color: np.ndarray
    xyz_box: np.ndarray
    valid: np.ndarray
    box_from_optical: np.ndarray


def render_capture(fx: float, seed: int, width: int = 640, height: int = 480) -> Capture:
    """Ray-cast a 0.4 x 0.4 x 0.3 m carton (5 mm walls) on a table, four cartons and two oranges on
    its floor, from a camera 0.75 m above the floor, slightly tilted and turned."""
    rng = np.random.default_rng(seed)
    box_from_optical = pose_matrix((0.012, -0.008, 0.75), (177.0, 2.0, 8.0))
    v, u = np.mgrid[0:height, 0:width] + 0.5
    rays = np.stack([(u - width / 2) / fx, (v - height / 2) / fx, np.ones_like(u)], -1).reshape(-1, 3)
    rays = rays @ box_from_optical[:3, :3].T
    eye = box_from_optical[:3, 3]
    w, h = 0.005, 0.3
    wall, floor = (180, 150, 110), (190, 160, 120)
    cuboids = [  # (low corner, high corner, colour), box frame: origin on the inner floor, z up
        ((-0.8, -0.8, -0.05), (0.8, 0.8, -w), (120, 90, 60)),  # table
        ((-0.2 - w, -0.2 - w, -w), (0.2 + w, 0.2 + w, 0.0), floor),
        ((-0.2 - w, -0.2 - w, -w), (-0.2, 0.2 + w, h), wall),
        ((0.2, -0.2 - w, -w), (0.2 + w, 0.2 + w, h), wall),
        ((-0.2, -0.2 - w, -w), (0.2, -0.2, h), wall),
        ((-0.2, 0.2, -w), (0.2, 0.2 + w, h), wall),
    ]
    for _ in range(4):
        sx, sy, sz = rng.uniform(0.05, 0.12), rng.uniform(0.04, 0.1), rng.uniform(0.03, 0.2)
        cx, cy = rng.uniform(-0.2 + sx / 2, 0.2 - sx / 2), rng.uniform(-0.2 + sy / 2, 0.2 - sy / 2)
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        cuboids.append(((cx - sx / 2, cy - sy / 2, 0.0), (cx + sx / 2, cy + sy / 2, sz), colour))
    t_hit = np.full(len(rays), np.inf)
    rgb = np.zeros((len(rays), 3))
    inv = 1.0 / np.where(np.abs(rays) < 1e-12, 1e-12, rays)
    for lo, hi, colour in cuboids:  # slab test
        t0, t1 = (np.array(lo) - eye) * inv, (np.array(hi) - eye) * inv
        near, far = np.minimum(t0, t1).max(axis=1), np.maximum(t0, t1).min(axis=1)
        hit = (near <= far) & (near > 0) & (near < t_hit)
        t_hit[hit], rgb[hit] = near[hit], colour
    for _ in range(2):
        r = rng.uniform(0.03, 0.045)
        centre = np.array([rng.uniform(-0.2 + r, 0.2 - r), rng.uniform(-0.2 + r, 0.2 - r), r])
        oc = eye - centre
        b, a = rays @ oc, (rays * rays).sum(axis=1)
        disc = b * b - a * (oc @ oc - r * r)
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        hit = (disc > 0) & (t > 0) & (t < t_hit)
        t_hit[hit], rgb[hit] = t[hit], (230, 130, 20)
    valid = np.isfinite(t_hit)
    xyz = eye + rays * np.where(valid, t_hit, 0.0)[:, None]
    return Capture(
        rgb.reshape(height, width, 3).astype(np.uint8),
        xyz.reshape(height, width, 3).astype(np.float32),
        valid.reshape(height, width),
        box_from_optical,
    )


def organised_cloud(capture: Capture, seed: int) -> tuple[np.ndarray, np.ndarray]:
    noise = SensorNoise(invalid_fraction=0.3)
    return sensor_cloud(capture, noise, np.random.default_rng(seed), organized=True)


# --- the reference implementations (the code before Open3D, verbatim) --------------------------


def numpy_crop(xyz, rgb, box_from_sensor, c: ConditioningConfig):
    pts = np.asarray(xyz, np.float64)
    finite = np.isfinite(pts).all(axis=1)
    pts = pts[finite] @ box_from_sensor[:3, :3].T + box_from_sensor[:3, 3]
    colours = rgb[finite]
    hx, hy = c.box.half_x - c.wall_margin, c.box.half_y - c.wall_margin
    inside = (
        (np.abs(pts[:, 0]) < hx)
        & (np.abs(pts[:, 1]) < hy)
        & (pts[:, 2] > -c.below_floor)
        & (pts[:, 2] < c.box.inner_z + c.max_above_rim)
    )
    return pts[inside], colours[inside], int(finite.sum())


def kdtree_outliers(xyz: np.ndarray, neighbors: int, std_ratio: float, workers: int = 1) -> np.ndarray:
    if neighbors <= 0 or len(xyz) <= neighbors:
        return np.ones(len(xyz), bool)
    dist, _ = cKDTree(xyz).query(xyz, k=neighbors + 1, workers=workers)
    mean = dist[:, 1:].mean(axis=1)
    return mean <= mean.mean() + std_ratio * mean.std()


# --- Open3D candidates ---------------------------------------------------------------------------


def matched_std_ratio(std_ratio: float, n: int) -> float:
    """Open3D's filters divide by N - 1 (Bessel), conditioning by N: this ratio gives the same bound."""
    return std_ratio * np.sqrt((n - 1) / n)


def open3d_legacy_outliers(
    xyz: np.ndarray, neighbors: int, std_ratio: float, matched: bool = True
) -> np.ndarray:
    """geometry.PointCloud.remove_statistical_outlier alone (its nb_neighbors counts the point
    itself), with parameters matched to conditioning's definition or as they are."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    if matched:
        _, kept = cloud.remove_statistical_outlier(neighbors + 1, matched_std_ratio(std_ratio, len(xyz)))
    else:
        _, kept = cloud.remove_statistical_outlier(neighbors, std_ratio)
    mask = np.zeros(len(xyz), bool)
    mask[np.asarray(kept, np.intp)] = True
    return mask


def open3d_tensor_outliers(xyz: np.ndarray, neighbors: int, std_ratio: float) -> np.ndarray:
    """t.geometry.PointCloud.remove_statistical_outliers: nb_neighbors counts the point itself."""
    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor.from_numpy(np.ascontiguousarray(xyz)))
    _, mask = cloud.remove_statistical_outliers(neighbors + 1, matched_std_ratio(std_ratio, len(xyz)))
    return mask.numpy()


def open3d_nns_outliers(xyz: np.ndarray, neighbors: int, std_ratio: float) -> np.ndarray:
    """Open3D's exact k-NN search (core.nns), the statistics in numpy as the old code had them."""
    pts = o3d.core.Tensor.from_numpy(np.ascontiguousarray(xyz))
    search = o3d.core.nns.NearestNeighborSearch(pts)
    search.knn_index()
    _, dist2 = search.knn_search(pts, neighbors + 1)  # ascending, the point itself first
    mean = np.sqrt(dist2.numpy())[:, 1:].mean(axis=1)
    return mean <= mean.mean() + std_ratio * mean.std()


def open3d_plane(xyz: np.ndarray, seed: int, probability: float) -> tuple[np.ndarray, float]:
    """segment_plane (RANSAC, then Open3D's own least-squares refit), normal towards the camera."""
    o3d.utility.random.seed(seed)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    model, _ = cloud.segment_plane(0.004, 3, 300, probability)
    n, d = model[:3] / np.linalg.norm(model[:3]), model[3] / np.linalg.norm(model[:3])
    return (-n, -d) if n[2] > 0 else (n, d)


def open3d_rectangle(xy: np.ndarray) -> tuple[float, float]:
    """Minimal oriented box of the points on a 1 mm slab: its two long sides are the rectangle's."""
    slab = np.vstack(
        [np.column_stack([xy, np.zeros(len(xy))]), np.column_stack([xy, np.full(len(xy), 1e-3)])]
    )
    obb = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(slab)).get_minimal_oriented_bounding_box()
    a, b, _ = sorted(np.asarray(obb.extent), reverse=True)
    return float(a), float(b)


# --- timing --------------------------------------------------------------------------------------


@contextmanager
def open3d_threads(n: int | None) -> Iterator[None]:
    o3d.utility.set_max_threads(n or 0)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(0)


def race(variants: dict[str, tuple[int | None, Callable[[], Any]]], repeat: int) -> tuple[dict, dict]:
    """Median seconds and last result of each variant, run interleaved (so load hits all alike)."""
    times: dict[str, list[float]] = {name: [] for name in variants}
    results: dict[str, Any] = {}
    for r in range(repeat + 1):
        for name, (threads, fn) in variants.items():
            with open3d_threads(threads):
                t = time.perf_counter()
                results[name] = fn()
                if r:  # the first round warms up
                    times[name].append(time.perf_counter() - t)
    return {name: statistics.median(ts) for name, ts in times.items()}, results


ROWS: list[tuple[str, ...]] = []


def report(step: str, medians: dict, agreement: dict[str, str]) -> None:
    reference = next(iter(medians))
    for name, seconds in medians.items():
        ratio = "-" if name == reference else f"{medians[reference] / seconds:.2f}x"
        ROWS.append((step, name, f"{1000 * seconds:.1f}", ratio, agreement.get(name, "")))


def mask_agreement(mask: np.ndarray, reference: np.ndarray) -> str:
    differ = int((mask != reference).sum())
    return f"{differ} of {len(mask)} points differ" if differ else f"identical ({int(mask.sum())} kept)"


# --- the steps -----------------------------------------------------------------------------------


def bench_crop(xyz, rgb, pose, config, threads, repeat) -> None:
    variants = {"numpy (old code)": (None, lambda: numpy_crop(xyz, rgb, pose, config))}
    for n in threads:  # remove_non_finite_points, transform, crop of a legacy PointCloud
        variants[f"conditioning.py now (open3d legacy), {n} thr"] = (
            n,
            lambda: conditioning.crop_to_box(xyz, rgb, pose, config),
        )
    medians, results = race(variants, repeat)
    ref_pts, ref_rgb, ref_finite = results["numpy (old code)"]
    agreement = {}
    for name, (pts, colours, n_finite) in results.items():
        if len(pts) != len(ref_pts) or n_finite != ref_finite:
            agreement[name] = f"{len(pts)} points kept vs {len(ref_pts)}"
        else:
            dev = float(np.abs(pts - ref_pts).max()) if len(pts) else 0.0
            same = "colours identical" if np.array_equal(colours, ref_rgb) else "COLOURS DIFFER"
            agreement[name] = f"same {len(pts)} points, |dxyz| <= {dev:.1e} m, {same}"
    report(f"crop ({len(xyz) // 1000}k organised, {ref_finite // 1000}k finite)", medians, agreement)


def bench_outliers(sample: np.ndarray, config: ConditioningConfig, threads, repeat) -> None:
    k, s = config.outlier_neighbors, config.outlier_std
    variants = {
        "scipy cKDTree (old code)": (None, lambda: kdtree_outliers(sample, k, s)),
        "scipy cKDTree, workers=2": (None, lambda: kdtree_outliers(sample, k, s, workers=2)),
    }
    for n in threads:
        variants[f"conditioning.py now (legacy, matched), {n} thr"] = (
            n,
            lambda: conditioning.remove_statistical_outliers(sample, k, s),
        )
        variants[f"open3d nns knn_search + numpy stats, {n} thr"] = (
            n,
            lambda: open3d_nns_outliers(sample, k, s),
        )
        variants[f"open3d tensor (matched), {n} thr"] = (n, lambda: open3d_tensor_outliers(sample, k, s))
    variants[f"open3d legacy, its own k={k} std={s}, {threads[-1]} thr"] = (
        threads[-1],
        lambda: open3d_legacy_outliers(sample, k, s, matched=False),
    )
    medians, results = race(variants, repeat)
    reference = results["scipy cKDTree (old code)"]
    report(
        f"outliers ({len(sample) // 1000}k pre-sample, k={k})",
        medians,
        {name: mask_agreement(mask, reference) for name, mask in results.items()},
    )


def bench_plane(xyz_sensor: np.ndarray, box_from_sensor: np.ndarray, threads, repeat, seed: int = 0) -> None:
    pts = np.asarray(xyz_sensor, np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    rng = np.random.default_rng(seed)  # the sample detect_box_frame takes
    sample = pts[rng.choice(len(pts), 20000, replace=False)]
    state = rng.bit_generator.state
    axis = np.array([0.0, 0.0, -1.0])
    # The truth: the table top (z = -5 mm) and the inner floor (z = 0) in the sensor frame.
    true_n = box_from_sensor[2, :3]
    true_d = {z: box_from_sensor[2, 3] - z for z in (-0.005, 0.0)}

    def numpy_plane():
        r = np.random.default_rng()
        r.bit_generator.state = state
        return fit_plane(sample, axis, r)

    variants: dict[str, tuple[int | None, Callable[[], Any]]] = {
        "numpy fit_plane (kept)": (None, numpy_plane)
    }
    for n in threads:
        variants[f"open3d segment_plane 300 it, {n} thr"] = (n, lambda: open3d_plane(sample, seed, 1.0))
        variants[f"open3d segment_plane early stop, {n} thr"] = (
            n,
            lambda: open3d_plane(sample, seed, 0.99999999),
        )
    medians, results = race(variants, repeat)
    n_ref, d_ref = results["numpy fit_plane (kept)"]
    agreement = {}
    for name, (n, d) in results.items():
        angle = np.degrees(np.arccos(np.clip(n @ n_ref, -1.0, 1.0)))
        truth = np.degrees(np.arccos(np.clip(n @ true_n, -1.0, 1.0)))
        off = min(abs(d - t) for t in true_d.values())
        agreement[name] = (
            f"{angle:.3f} deg, {1000 * abs(d - d_ref):.2f} mm (truth: {truth:.3f} deg, {1000 * off:.2f} mm)"
        )
        if name.startswith("open3d"):  # the same seed again, and on the other thread count
            first = name.rsplit(", ", 1)[0] + f", {threads[0]} thr"
            with open3d_threads(int(name.rsplit(", ", 1)[1].split()[0])):
                again = open3d_plane(sample, seed, 1.0 if "300" in name else 0.99999999)
            agreement[name] += ", rerun " + ("identical" if np.array_equal(again[0], n) else "DIFFERS")
            if first != name:
                same = np.array_equal(results[first][0], n)
                agreement[name] += f", {'=' if same else 'differs from'} {threads[0]} thr"
    report("plane (20k sample, 300 it, 4 mm)", medians, agreement)


def bench_rectangle(xyz_sensor: np.ndarray, threads, repeat) -> None:
    found = detect_box_frame(xyz_sensor, BoxSpec())
    pts = np.asarray(xyz_sensor, np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)] @ found.box_from_sensor[:3, :3].T + found.box_from_sensor[:3, 3]
    xy = pts[np.abs(pts[:, 2] - 0.3) < 0.015 - 0.001, :2]  # the wall tops, in the found frame
    variants: dict[str, tuple[int | None, Callable[[], Any]]] = {
        "scipy hull + calipers (kept)": (None, lambda: tuple(sorted(min_area_rectangle(xy)[2], reverse=True)))
    }
    for n in threads:
        variants[f"open3d minimal OBB, {n} thr"] = (n, lambda: open3d_rectangle(xy))
    medians, results = race(variants, repeat)
    ref = np.array(results["scipy hull + calipers (kept)"])
    agreement = {
        name: f"sides differ by {1000 * np.abs(np.array(size) - ref).max():.3f} mm"
        for name, size in results.items()
    }
    report(f"rectangle ({len(xy)} rim points)", medians, agreement)


@contextmanager
def old_conditioning() -> Iterator[None]:
    """condition_cloud with its steps swapped back to the old numpy/scipy code."""
    saved = conditioning.crop_to_box, conditioning.remove_statistical_outliers
    conditioning.crop_to_box, conditioning.remove_statistical_outliers = numpy_crop, kdtree_outliers
    try:
        yield
    finally:
        conditioning.crop_to_box, conditioning.remove_statistical_outliers = saved


def bench_end_to_end(xyz, rgb, pose, config, wide_xyz, threads, repeat) -> None:
    def old():
        with old_conditioning():
            return condition_cloud(xyz, rgb, pose, config)

    variants: dict[str, tuple[int | None, Callable[[], Any]]] = {"old code": (None, old)}
    for n in threads:
        variants[f"conditioning.py now, {n} thr"] = (n, lambda: condition_cloud(xyz, rgb, pose, config))
    medians, results = race(variants, repeat)
    ref = results["old code"]
    agreement = {}
    for name, out in results.items():
        if np.array_equal(out.xyz, ref.xyz) and np.array_equal(out.rgb, ref.rgb):
            agreement[name] = f"identical output, stats {out.stats}"
        else:
            rows = int((out.xyz != ref.xyz).any(axis=1).sum())
            dev = float(np.abs(out.xyz - ref.xyz).max())
            same_rgb = "same" if np.array_equal(out.rgb, ref.rgb) else "DIFFERENT"
            agreement[name] = f"{rows} points differ (|dxyz| <= {dev:.1e} m), {same_rgb} colours"
    report("e2e condition_cloud", medians, agreement)

    variants = {"detect_box_frame (unchanged)": (None, lambda: detect_box_frame(wide_xyz, BoxSpec()))}
    medians, _ = race(variants, repeat)
    report("e2e detect_box_frame", medians, {})


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeat", type=int, default=9, help="timed rounds per step (after one warm-up)")
    parser.add_argument("--threads", default="1,2", help="Open3D thread counts to try (0: its default)")
    args = parser.parse_args()
    threads = [int(t) for t in args.threads.split(",")]
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), "")
    except OSError:
        model = ""
    model = model or platform.processor() or platform.machine()
    print(
        f"{model}, {os.cpu_count()} cores; numpy {np.__version__}, scipy {scipy.__version__}, "
        f"open3d {o3d.__version__} (default {o3d.utility.get_max_threads()} threads)"
    )
    t0 = time.perf_counter()
    config = ConditioningConfig()
    sim = render_capture(fx=615.0, seed=0)  # the simulator's camera: what conditioning gets
    xyz, rgb = organised_cloud(sim, seed=0)
    wide = render_capture(fx=385.0, seed=1)  # a wider lens: all four wall tops, for detection
    wide_xyz, _ = organised_cloud(wide, seed=1)
    captured: list[np.ndarray] = []  # the pre-sample condition_cloud feeds the outlier step
    real_filter = conditioning.remove_statistical_outliers
    conditioning.remove_statistical_outliers = lambda p, k, s: (
        captured.append(p.copy()) or real_filter(p, k, s)
    )
    try:
        condition_cloud(xyz, rgb, sim.box_from_optical, config)
    finally:
        conditioning.remove_statistical_outliers = real_filter
    print(
        f"inputs: {len(xyz)} points ({np.isnan(xyz[:, 0]).mean():.0%} NaN), outlier pre-sample "
        f"{len(captured[0])} points; built in {time.perf_counter() - t0:.1f} s"
    )

    bench_crop(xyz, rgb, sim.box_from_optical, config, threads, args.repeat)
    bench_outliers(captured[0], config, threads, args.repeat)
    bench_plane(wide_xyz, wide.box_from_optical, threads, args.repeat)
    bench_rectangle(wide_xyz, threads, args.repeat)
    bench_end_to_end(xyz, rgb, sim.box_from_optical, config, wide_xyz, threads, args.repeat)

    header = ("step", "variant", "ms (median)", "ratio", "agreement with the first row of its step")
    widths = [max(len(r[i]) for r in [header, *ROWS]) for i in range(len(header))]
    print()
    for i, row in enumerate([header, *ROWS]):
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
        if i == 0:
            print("  ".join("-" * w for w in widths))

    # Coincident points: what the legacy filter does that no parameter matches, and the fallback.
    cloud = captured[0].copy()
    cloud[: 2 * config.outlier_neighbors] = cloud[0]  # 32 copies of one point
    ref = kdtree_outliers(cloud, config.outlier_neighbors, config.outlier_std)
    print()
    for name, fn in (
        ("conditioning.py now", conditioning.remove_statistical_outliers),
        ("open3d legacy (matched) alone", open3d_legacy_outliers),
        ("open3d nns + numpy stats", open3d_nns_outliers),
        ("open3d tensor (matched)", open3d_tensor_outliers),
    ):
        mask = fn(cloud, config.outlier_neighbors, config.outlier_std)
        print(f"pre-sample with 32 copies of one point, {name}: {mask_agreement(mask, ref)}")
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
