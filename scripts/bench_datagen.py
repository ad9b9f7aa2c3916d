#!/usr/bin/env python3
"""Benchmark of data generation: labelled trials per second per worker, and scaling from 1 to 2 workers.

Runs the real generator on a throw-away folder, with the default dataset settings (10k-point
scene clouds, 16 trials per scene), first with one worker then with two. Reports wall-clock
throughput including start-up (renderer warm-up, about 4 s per worker) and steady state.
Figures, not a timed test.

    .venv/bin/python scripts/bench_datagen.py [--scenes 192] [--labels semantic]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

from pack_sim.datagen.dataset import DatasetConfig
from pack_sim.datagen.generator import ShardGenerator, generate_dataset


def steady_state(config: DatasetConfig, scenes: int) -> float:
    """Trials/s of one in-process generator after warm-up (one shard of `scenes` scenes)."""
    gen = ShardGenerator(DatasetConfig(**{**config.to_dict(), "scenes": scenes + 1, "shard_size": 1}))
    gen.generate(0)  # warm-up: renderer pipelines, asset cache, item clouds
    t = time.perf_counter()
    trials = 0
    for shard in range(1, scenes + 1):
        arrays, _ = gen.generate(shard)
        trials += len(arrays["label"])
    return trials / (time.perf_counter() - t)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scenes", type=int, default=192)
    parser.add_argument("--labels", choices=["semantic", "stability"], default="semantic")
    args = parser.parse_args()
    config = DatasetConfig(labels=args.labels, scenes=args.scenes, shard_size=4)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"{args.labels} labels, {args.scenes} scenes x {config.trials_per_scene} trials, "
        f"n = m = {config.n_points}"
    )
    rates = {}
    print("| workers | wall s | labelled trials/s | per worker | scenes/s |")
    print("|---|---|---|---|---|")
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            manifest = generate_dataset(config, tmp, workers=workers, progress=False)
            wall = time.perf_counter() - t
        trials = manifest.to_dict()["totals"]["trials"]
        rates[workers] = trials / wall
        rate = trials / wall
        print(f"| {workers} | {wall:.1f} | {rate:.1f} | {rate / workers:.1f} | {args.scenes / wall:.2f} |")
    print(f"scaling 1 -> 2 workers: {rates[2] / rates[1]:.2f}x (wall clock, including start-up)")
    print(f"steady state, one worker: {steady_state(config, 16):.1f} labelled trials/s")


if __name__ == "__main__":
    main()
