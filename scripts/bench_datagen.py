#!/usr/bin/env python3
"""Benchmark of data generation: labelled trials per CPU-second per worker, against a bare physics
loop of the same drops measured in the same run, and wall-clock scaling from 1 to 2 workers.

The anchor, the bare physics loop: for every trial the generator ran, the same scene is built
again the same way (a fresh physics world from the scene's seed; not timed), and the loop adds the
same item at the same spawn pose (x, y, the generator's spawn height and yaw), steps exactly as
many physics steps as that trial took, removes the item and restores the scene state; nothing
else: no drop-height raycasts, no rest checks, no contacts, no render, no scene building, no
labels. Its trials per CPU-second is what a worker would reach if all it did were the physics of
the trials it labels. Because it steps what the generator stepped, fewer steps per trial speed up
both, and the ratio (generator / anchor) is the share of a worker's time that goes to the trials'
physics; steps per trial are printed beside it.

The generator and the anchor run in one child process set up like a generate_data worker (one
render / BLAS thread), alternating by rounds of a few scenes on the same scenes; the figures are
CPU seconds of that process (renderer threads included), so other load on the machine matters
less than for wall clock; the ratio is the median of the rounds' ratios. Warm-up scenes come first
and are not counted (renderer pipelines, window cameras, item assets: with ``--recipe variety`` a
worker meets new item looks for its first few hundred scenes). Then the real generator runs on a
throw-away folder with 1 and with 2 worker processes, wall clock including start-up (renderer
warm-up, about 4 s per worker). Figures, not a timed test.

    .venv/bin/python scripts/bench_datagen.py [--recipe default|variety] [--rounds 8]
        [--round-scenes 6] [--warm-scenes N] [--scenes 192] [--no-scaling]

``--recipe variety`` is the shipped dataset's recipe (``make data``: variety items, 30 % order
prefixes, half the drops aimed); ``default`` is DatasetConfig's defaults.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import tempfile
import time

from bench_foundation import machine

from pack_sim.datagen.dataset import DatasetConfig
from pack_sim.datagen.generator import (
    SceneSample,
    ShardGenerator,
    build_scene_for,
    generate_dataset,
    single_threaded_children,
)

RECIPES = {
    "default": {},
    "variety": {"variety": True, "order_fraction": 0.3, "proposal_fraction": 0.5},
}


def bare_physics(gen: ShardGenerator, samples: list[SceneSample]) -> tuple[float, int]:
    """CPU seconds and trials of the bare physics loop over `samples`' drops (see the docstring)."""
    sim, cpu, trials = gen.sim, 0.0, 0
    dt = sim.world.physics.timestep
    for sample in samples:
        build_scene_for(sim, gen.config, sample.scene_index)  # the same scene, not timed
        world = sim.world
        step = world.scene.step
        drops = [
            (t["outcome"], int(round(t["outcome"].sim_time / dt))) for t in sample.trials
        ]  # sim_time counts every step of the trial
        t0 = time.process_time()
        for out, steps in drops:
            state = world.save_state()
            placed = world.add_item(out.item, (out.x, out.y, out.spawn_z), out.yaw)
            for _ in range(steps):
                step()
            world.remove_item(placed.instance)
            world.restore_state(state)
        cpu += time.process_time() - t0
        trials += len(drops)
    return cpu, trials


def measure_rounds(config: DatasetConfig, rounds: int, round_scenes: int, warm_scenes: int) -> list[dict]:
    """In a worker-like process: after `warm_scenes` scenes of warm-up, per round the generator's
    CPU s on `round_scenes` scenes (one shard, everything included), then the bare physics loop on
    the same drops."""
    warm = -(-warm_scenes // round_scenes)
    scenes = (warm + rounds) * round_scenes
    gen = ShardGenerator(DatasetConfig(**{**config.to_dict(), "scenes": scenes, "shard_size": round_scenes}))
    for shard in range(warm):
        gen.generate(shard)  # renderer pipelines, window cameras, assets and item clouds
    dt = gen.sim.world.physics.timestep
    out = []
    for shard in range(warm, warm + rounds):
        samples: list[SceneSample] = []
        t0 = time.process_time()
        arrays, _header = gen.generate(shard, on_sample=samples.append)
        gen_cpu = time.process_time() - t0
        bare_cpu, bare_trials = bare_physics(gen, samples)
        steps = [t["outcome"].sim_time / dt for s in samples for t in s.trials]
        out.append(
            {
                "scenes": len(samples),
                "trials": int(len(arrays["label"])),
                "gen_cpu": gen_cpu,
                "bare_cpu": bare_cpu,
                "bare_trials": bare_trials,
                "steps": sum(steps) / max(1, len(steps)),
                "stable": float(arrays["stable"].mean()),
                "label": float(arrays["label"].mean()),
            }
        )
    return out


def _child(config: DatasetConfig, rounds: int, round_scenes: int, warm_scenes: int, queue) -> None:
    queue.put(measure_rounds(config, rounds, round_scenes, warm_scenes))


def steady_state_vs_bare(
    config: DatasetConfig, rounds: int, round_scenes: int, warm_scenes: int
) -> list[dict]:
    """measure_rounds in a spawned child with generate_data's worker settings (one thread each)."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    with single_threaded_children():
        proc = ctx.Process(target=_child, args=(config, rounds, round_scenes, warm_scenes, queue))
        proc.start()
    result = queue.get()
    proc.join()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--recipe", choices=sorted(RECIPES), default="default")
    parser.add_argument("--labels", choices=["semantic", "stability"], default="semantic")
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--round-scenes", type=int, default=6)
    parser.add_argument(
        "--warm-scenes",
        type=int,
        default=None,
        help="warm-up scenes, not counted (default: one round; 'variety' meets new item looks for "
        "about the first 200 scenes of a worker, each look built once per process)",
    )
    parser.add_argument("--scenes", type=int, default=192, help="scenes of the 1 / 2 worker runs")
    parser.add_argument("--no-scaling", action="store_true", help="skip the 1 / 2 worker runs")
    args = parser.parse_args()
    config = DatasetConfig(labels=args.labels, scenes=args.scenes, shard_size=4, **RECIPES[args.recipe])
    print(
        f"machine: {machine()}; load average {os.getloadavg()[0]:.1f} at start\n"
        f"recipe {args.recipe}, {args.labels} labels, {config.trials_per_scene} trials a scene, "
        f"n = m = {config.n_points}"
    )

    warm = args.round_scenes if args.warm_scenes is None else args.warm_scenes
    counted = steady_state_vs_bare(config, args.rounds, args.round_scenes, warm)
    print(
        f"\nOne worker, steady state ({len(counted)} rounds of {args.round_scenes} scenes after {warm} "
        "warm-up scenes; CPU seconds of the worker process):\n"
    )
    print("| round | steps/trial | generator trials/CPU-s | bare physics trials/CPU-s | ratio |")
    print("|---|---|---|---|---|")
    ratios = []
    for k, r in enumerate(counted, 1):
        gen_rate, bare_rate = r["trials"] / r["gen_cpu"], r["bare_trials"] / r["bare_cpu"]
        ratios.append(gen_rate / bare_rate)
        print(f"| {k} | {r['steps']:.1f} | {gen_rate:.1f} | {bare_rate:.1f} | {ratios[-1]:.3f} |")
    trials = sum(r["trials"] for r in counted)
    bare_trials = sum(r["bare_trials"] for r in counted)
    gen_cpu, bare_cpu = sum(r["gen_cpu"] for r in counted), sum(r["bare_cpu"] for r in counted)
    scenes = sum(r["scenes"] for r in counted)
    steps = sum(r["steps"] * r["trials"] for r in counted) / trials
    gen_rate, bare_rate = trials / gen_cpu, bare_trials / bare_cpu
    print(f"| all | {steps:.1f} | {gen_rate:.1f} | {bare_rate:.1f} | {gen_rate / bare_rate:.3f} |")
    print(
        f"\nratio generator / bare physics: median of rounds {statistics.median(ratios):.3f} "
        f"(min {min(ratios):.3f}, max {max(ratios):.3f}); per scene the generator took "
        f"{1e3 * gen_cpu / scenes:.0f} CPU-ms, the bare physics of its trials {1e3 * bare_cpu / scenes:.0f}; "
        f"stable {sum(r['stable'] * r['trials'] for r in counted) / trials:.3f}, "
        f"positive {sum(r['label'] * r['trials'] for r in counted) / trials:.3f}"
    )
    if args.no_scaling:
        return

    rates = {}
    print(f"\nReal generator, {args.scenes} scenes in shards of 4, wall clock including start-up:\n")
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


if __name__ == "__main__":
    main()
