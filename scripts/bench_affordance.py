#!/usr/bin/env python3
"""Benchmark of the affordance network: dense inference against its compute floor, and training.

Dense inference runs end to end at the thesis's sizes (a 10,000-point scene cloud from the real
simulator camera and a 10,000-point complete item cloud) for one yaw and for two (0 and 90 degrees,
what the packer scores), both cold (the item backbone in the call, as `dense_affordance`) and warm
(the item's encoding reused, as `AffordancePredictor` does for every scene after an item's first).

The floor is the run's own matrix-product FLOPs (torch.utils.flop_counter) at the speed of an
sgemm probe measured in the same round, so a busy machine moves floor and run together; rounds
interleave the probe and every variant, and each figure is the median over rounds of its ratio.
Two probes: the network's dominant product (65,536 x 64 @ 64 x 64, one kernel-MLP layer over all
512 x 128 kernel points) and a 2048^3 sgemm (the CPU's peak). Training throughput is labelled
trials per second of full training steps on real generated data. Figures, not a timed test.

    .venv/bin/python scripts/bench_affordance.py [--checkpoint developed] [--runs 7] [--compile]
    .venv/bin/python scripts/bench_affordance.py --reference   # also time the pre-optimisation code
    .venv/bin/python scripts/bench_affordance.py --box-turns 2  # also the symmetry average (warm)
    .venv/bin/python scripts/bench_affordance.py --exact-read  # also the same weights, exact kernel read
    .venv/bin/python scripts/bench_affordance.py --malloc-defaults  # glibc's own malloc thresholds
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from bench_foundation import machine
from torch.utils.flop_counter import FlopCounterMode

from pack_affordance.inference.predictor import AffordancePredictor, dense_affordance
from pack_affordance.network.checkpoint import load_checkpoint, resolve_checkpoint
from pack_affordance.network.model import AffordanceNet, head_macs, parameter_count, with_kernel_lattice
from pack_affordance.training.data import load_dataset, make_batch
from pack_affordance.training.loop import TrainConfig, batch_loss

YAWS = {1: (0.0,), 2: (0.0, np.pi / 2)}


def sgemm_rate(m: int, k: int, n: int, repeats: int = 3) -> float:
    """FLOP/s of the fastest of `repeats` (m x k) @ (k x n) float32 products."""
    a, b = torch.randn(m, k), torch.randn(k, n)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2.0 * m * k * n / best


def flops(fn: Callable[[], object]) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def timed(fn: Callable[[dict], object]) -> tuple[float, dict[str, float]]:
    stages: dict[str, float] = {}
    t = time.perf_counter()
    fn(stages)
    return time.perf_counter() - t, stages


def bench_inference(
    path: Path,
    runs: int,
    compile: bool,
    reference: bool,
    box_turns: int,
    exact: bool,
    keep_freed_memory: bool = True,
) -> None:
    from pack_sim.packing_sim import PackingSim

    sim = PackingSim(n_points=10000)
    sim.reset(1, ["cracker_box", "apple", "pudding_box", "orange"], "semantic")
    scene = sim.observe(seed=1).cloud
    item = sim.item_cloud("sugar_box", 10000)
    print(f"scene cloud {len(scene.xyz)} points, item cloud {len(item.xyz)} points")
    predictor = AffordancePredictor(path, compile=compile, keep_freed_memory=keep_freed_memory)
    print("glibc malloc: " + ("freed memory kept (allocator)" if keep_freed_memory else "its defaults"))
    model = predictor.model
    s, i = (scene.xyz, scene.rgb), (item.xyz, item.rgb)
    if compile:
        t = time.perf_counter()
        predictor.predict(*s, *i, YAWS[2])
        print(f"torch.compile: first call {time.perf_counter() - t:.1f} s (compiles or loads the cache)")
    encoded = predictor.encode_item(*i)
    variants: dict[str, Callable[[dict], object]] = {}
    for ny in (1, 2):
        yaws = YAWS[ny]
        variants[f"cold, {ny} yaw"] = lambda st, y=yaws: dense_affordance(model, *s, *i, y, timings=st)
        variants[f"warm, {ny} yaw"] = lambda st, y=yaws: predictor.predict(
            *s, *i, y, item=encoded, timings=st
        )
    if box_turns > 1:
        for ny in (1, 2):
            variants[f"warm, {ny} yaw, box_turns {box_turns}"] = lambda st, y=YAWS[ny]: predictor.predict(
                *s, *i, y, item=encoded, timings=st, box_turns=box_turns
            )
    if exact and model.config.kernel_lattice:
        plain = with_kernel_lattice(model, 0.0)
        for ny in (1, 2):
            variants[f"cold, {ny} yaw, exact read"] = lambda st, y=YAWS[ny]: dense_affordance(
                plain, *s, *i, y, timings=st
            )
    if reference:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from test_affordance_inference_exact import reference_dense

        for ny in (1, 2):
            variants[f"before (pre-optimisation code), {ny} yaw"] = lambda st, y=YAWS[ny]: reference_dense(
                model, *s, *i, y
            )
    count = {name: flops(lambda f=fn: f({})) for name, fn in variants.items()}
    for fn in variants.values():  # warm-up: allocations, lazy imports, Open3D, scipy
        fn({})
    ratio: dict[str, dict[str, list[float]]] = {name: {"head": [], "peak": []} for name in variants}
    totals: dict[str, list[float]] = {name: [] for name in variants}
    stages: dict[str, list[dict[str, float]]] = {name: [] for name in variants}
    rates: dict[str, list[float]] = {"head": [], "peak": []}
    for _ in range(runs):
        head, peak = sgemm_rate(65536, 64, 64), sgemm_rate(2048, 2048, 2048)
        rates["head"].append(head)
        rates["peak"].append(peak)
        for name, fn in variants.items():
            seconds, st = timed(fn)
            totals[name].append(seconds)
            stages[name].append(st)
            ratio[name]["head"].append(seconds / (count[name] / head))
            ratio[name]["peak"].append(seconds / (count[name] / peak))
    med = statistics.median
    print(
        f"sgemm probes, median of {runs} rounds: {med(rates['head']) / 1e9:.0f} GFLOP/s at "
        f"65536 x 64 @ 64 x 64, {med(rates['peak']) / 1e9:.0f} GFLOP/s at 2048^3"
    )
    print()
    columns = (
        "dense inference, 10k x 10k",
        "GFLOP",
        "median ms (min, max)",
        "x floor (head probe)",
        "x floor (peak)",
    )
    print("| " + " | ".join(columns) + " |")
    print("|---|---|---|---|---|")
    for name in variants:
        ms = [1000 * t for t in totals[name]]
        print(
            f"| {name} | {count[name] / 1e9:.2f} | {med(ms):.0f} ({min(ms):.0f}, {max(ms):.0f}) | "
            f"{med(ratio[name]['head']):.1f}x | {med(ratio[name]['peak']):.1f}x |"
        )
    for kind in ("cold", "warm"):
        two = [b / a for a, b in zip(totals[f"{kind}, 1 yaw"], totals[f"{kind}, 2 yaw"])]
        print(f"\n{kind}: 2 yaws / 1 yaw = {med(two):.2f} (median of per-round ratios)")
    for ny in (1, 2) if box_turns > 1 else ():
        plain, turned = totals[f"warm, {ny} yaw"], totals[f"warm, {ny} yaw, box_turns {box_turns}"]
        print(
            f"warm, {ny} yaw: box_turns {box_turns} / off = {med(b / a for a, b in zip(plain, turned)):.2f}"
        )
    order = [n for n in ("cold, 1 yaw", "cold, 2 yaw", "warm, 1 yaw", "warm, 2 yaw") if n in variants]
    order += [n for n in variants if n.endswith("exact read")]
    print("\n| stage, median ms | " + " | ".join(order) + " |")
    print("|---" * (len(order) + 1) + "|")
    for stage in stages["cold, 1 yaw"][0]:
        cells = " | ".join(f"{1000 * med(st[stage] for st in stages[name]):.1f}" for name in order)
        print(f"| {stage} | {cells} |")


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
    parser.add_argument("--runs", type=int, default=7, help="interleaved rounds of probes and variants")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--compile", action="store_true", help="torch.compile the kernel head (opt-in)")
    parser.add_argument(
        "--reference", action="store_true", help="also time the pre-optimisation code (tests/ reference)"
    )
    parser.add_argument(
        "--exact-read", action="store_true", help="also the same weights with the exact kernel read (cold)"
    )
    parser.add_argument(
        "--box-turns", type=int, choices=(1, 2, 4), default=1, help="also time the symmetry average (warm)"
    )
    parser.add_argument(
        "--malloc-defaults",
        action="store_true",
        help="leave glibc's malloc thresholds as they are (AffordancePredictor(keep_freed_memory=False))",
    )
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"machine: {machine()}, torch {torch.__version__} with {torch.get_num_threads()} threads")
    path = resolve_checkpoint(args.checkpoint)
    model, _ = load_checkpoint(path)
    cfg = model.config
    print(
        f"model: {cfg.features}, {parameter_count(model)} parameters; scene backbone on "
        f"{cfg.scene_points} points, item backbone on {cfg.item_points}, kernel {cfg.kernel_points} points, "
        f"k = {cfg.query_points} queries; kernel head {head_macs(cfg) / 1e9:.2f} GMAC per yaw; kernel read "
        + (f"through a {100 * cfg.kernel_lattice:g} cm lattice" if cfg.kernel_lattice else "exact (3-NN)")
    )
    bench_inference(
        path,
        args.runs,
        args.compile,
        args.reference,
        args.box_turns,
        args.exact_read,
        keep_freed_memory=not args.malloc_defaults,
    )
    if Path(args.data, "manifest.json").is_file():
        bench_training(model, Path(args.data), args.steps)
    else:
        print(f"training: skipped, no dataset at {args.data} (make data)")
    print(f"peak resident memory: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
