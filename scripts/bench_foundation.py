#!/usr/bin/env python3
"""Benchmark of the foundation: scene build + settle, render, placement trial, PointCloud2 codec.

Prints a Markdown table of medians (with min/max) for the README. Figures, not a timed test:
these machines are noisy, so nothing here asserts a speed.

    .venv/bin/python scripts/bench_foundation.py [--scenes 10] [--trials 50]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from pack_msgs_py.bench import benchmark_codec
from pack_sim.camera import scene_cloud
from pack_sim.packing_sim import PackingSim


def stats_ms(samples: list[float]) -> str:
    ms = [s * 1e3 for s in samples]
    return f"{statistics.median(ms):.1f} (min {min(ms):.1f}, max {max(ms):.1f}, n={len(ms)})"


def machine() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), "")
    except OSError:
        model = platform.processor()
    return f"{model or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scenes", type=int, default=10)
    parser.add_argument("--trials", type=int, default=50)
    args = parser.parse_args()

    t0 = time.perf_counter()
    sim = PackingSim(n_points=10000)
    world_s = time.perf_counter() - t0

    build: list[float] = []
    n_items: list[int] = []
    for seed in range(args.scenes):
        t = time.perf_counter()
        scene = sim.reset(seed)
        build.append(time.perf_counter() - t)
        n_items.append(len([p for p in scene.placements if p.instance]))

    t = time.perf_counter()
    sim.observe()
    first_render = time.perf_counter() - t
    render, cloud = [], []
    for k in range(10):
        t = time.perf_counter()
        frame = sim.camera.capture()
        t_cap = time.perf_counter()
        scene_cloud(frame, sim.view, 10000, seed=k)
        render.append(t_cap - t)
        cloud.append(time.perf_counter() - t_cap)

    rng = np.random.default_rng(0)
    trials, sim_times, stable = [], [], 0
    items = ["sugar_box", "apple", "bleach_cleanser", "pudding_box", "chips_can", "banana", "orange"]
    for k in range(args.trials):
        x, y = rng.uniform(-0.17, 0.17, 2)
        t = time.perf_counter()
        out = sim.trial(items[k % len(items)], float(x), float(y), float(rng.uniform(0, np.pi)))
        trials.append(time.perf_counter() - t)
        sim_times.append(out.sim_time)
        stable += out.stable

    codec = benchmark_codec(10000, 200)

    print(f"machine: {machine()}")
    print(f"world + camera construction: {world_s * 1e3:.0f} ms\n")
    print("| step | median ms (min, max, n) |")
    print("|---|---|")
    print(f"| scene build + settle ({statistics.mean(n_items):.1f} items avg) | {stats_ms(build)} |")
    print(f"| first render (renderer warm-up) | {first_render * 1e3:.0f} |")
    print(f"| render 640x480 (Color, Position, Segmentation) | {stats_ms(render)} |")
    print(f"| crop + downsample to 10k scene cloud | {stats_ms(cloud)} |")
    print(
        f"| placement trial (simulated {statistics.median(sim_times):.2f} s median, "
        f"{stable}/{len(trials)} stable) | {stats_ms(trials)} |"
    )
    print(f"| PointCloud2 encode, 10k xyz+rgb+affordance | {codec['encode_ms']:.3f} |")
    print(f"| PointCloud2 decode, 10k | {codec['decode_ms']:.3f} |")
    ser, deser = codec["serialize_ms"], codec["deserialize_ms"]
    print(f"| rclpy serialize / deserialize, 10k | {ser:.3f} / {deser:.3f} |")


if __name__ == "__main__":
    main()
