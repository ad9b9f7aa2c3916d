#!/usr/bin/env python3
"""Benchmark of the affordance network: dense inference time and training throughput on this CPU.

Dense inference runs end to end at the thesis's sizes (a 10,000-point scene cloud from the real
simulator camera and a 10,000-point complete item cloud), with the per-stage breakdown, for one
yaw and for two (0 and 90 degrees, what the packer scores). Training throughput is labelled trials
per second of full training steps (batch assembly with augmentation, forward, backward, Adam) on
real generated data. Figures, not a timed test.

    .venv/bin/python scripts/bench_affordance.py [--checkpoint developed] [--data data/semantic]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from bench_foundation import machine
from torch.utils.flop_counter import FlopCounterMode

from pack_affordance.checkpoint import load_checkpoint, resolve_checkpoint
from pack_affordance.inference import dense_affordance
from pack_affordance.model import AffordanceNet, head_macs, parameter_count
from pack_affordance.training import TrainConfig, batch_loss
from pack_affordance.training_data import load_dataset, make_batch


def bench_inference(model: AffordanceNet, runs: int) -> None:
    from pack_sim.packing_sim import PackingSim

    sim = PackingSim(n_points=10000)
    sim.reset(1, ["cracker_box", "apple", "pudding_box", "orange"], "semantic")
    scene = sim.observe(seed=1).cloud
    item = sim.item_cloud("sugar_box", 10000)
    print(f"scene cloud {len(scene.xyz)} points, item cloud {len(item.xyz)} points")
    with FlopCounterMode(display=False) as counter:
        dense_affordance(model, scene.xyz, scene.rgb, item.xyz, item.rgb, (0.0,))
    print(f"dense inference, 1 yaw: {counter.get_total_flops() / 1e9:.1f} GFLOP in matrix products")
    for yaws in ((0.0,), (0.0, np.pi / 2)):
        totals, stages = [], []
        for r in range(runs + 1):
            timings: dict[str, float] = {}
            t = time.perf_counter()
            dense_affordance(model, scene.xyz, scene.rgb, item.xyz, item.rgb, yaws, seed=r, timings=timings)
            if r:  # the first run warms up allocations
                totals.append(time.perf_counter() - t)
                stages.append(timings)
        print(
            f"dense inference, {len(yaws)} yaw(s): median {1000 * statistics.median(totals):.0f} ms, "
            f"min {1000 * min(totals):.0f} ms, max {1000 * max(totals):.0f} ms over {runs} runs"
        )
        for name in stages[0]:
            print(f"    {name:16s} {1000 * statistics.median(s[name] for s in stages):7.1f} ms")


def bench_training(model: AffordanceNet, data_dir: Path, steps: int) -> None:
    cfg = TrainConfig()
    data, _ = load_dataset(data_dir, shards=list(range(4)), progress=False)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    rng = np.random.default_rng(0)
    times, trials, assembly = [], 0, []
    for step in range(steps + 1):
        t = time.perf_counter()
        scenes = rng.choice(data.num_scenes, cfg.batch_scenes, replace=False)
        batch = make_batch(data, scenes, model.config, cfg.augment, rng)
        t_batch = time.perf_counter()
        loss, _ = batch_loss(model, batch, 2.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step:
            times.append(time.perf_counter() - t)
            assembly.append(t_batch - t)
            trials += int(batch.mask.sum())
    print(
        f"training: {trials / sum(times):.0f} labelled trials/s ({cfg.batch_scenes} scenes x 16 trials "
        f"per step, {1000 * statistics.median(times):.0f} ms per step, of which batch assembly "
        f"{1000 * statistics.median(assembly):.0f} ms), {steps} steps"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--checkpoint", default="developed", help="shipped name or checkpoint path")
    parser.add_argument("--data", default="data/semantic", help="dataset for the training benchmark")
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"machine: {machine()}, torch {torch.__version__} with {torch.get_num_threads()} threads")
    model, _ = load_checkpoint(resolve_checkpoint(args.checkpoint))
    cfg = model.config
    print(
        f"model: {cfg.features}, {parameter_count(model)} parameters; scene backbone on "
        f"{cfg.scene_points} points, item backbone on {cfg.item_points}, kernel {cfg.kernel_points} points, "
        f"k = {cfg.query_points} queries; kernel head {head_macs(cfg) / 1e9:.2f} GMAC per yaw"
    )
    bench_inference(model, args.runs)
    if Path(args.data, "manifest.json").is_file():
        bench_training(model, Path(args.data), args.steps)
    else:
        print(f"training: skipped, no dataset at {args.data} (make data)")
    print(f"peak resident memory: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
