#!/usr/bin/env python3
"""Benchmark of the distributed engines on this machine: data generation with the local process
pool vs Ray (1 and 2 workers), and training with 1 vs 2 DDP ranks (torchrun, gloo on 127.0.0.1).

Generation: the real generator on a throw-away folder; the runs interleave (local 1, Ray 1, local
2, Ray 2) so machine noise hits both engines alike. Ray's figure is from submitting the tasks to the
last shard adopted, on a Ray instance started beforehand (as a cluster is already up): it includes
each Ray worker's start-up and renderer warm-up, as the local pool's figure includes its workers'.
Training: train_affordance on the generated data, trials/s of the second epoch from log.csv
(global: all ranks' trials over the epoch's wall time). Efficiency = rate(n) / (n x rate(1)) with
the same threads per process. Figures, not a timed test.

    .venv/bin/python scripts/bench_distributed.py [--scenes 40] [--epochs 2]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_foundation import machine

from pack_sim.datagen.dataset import DatasetConfig
from pack_sim.datagen.generator import generate_dataset

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # keep Ray on loopback here
BIN = Path(sys.executable).parent


def time_local(config: DatasetConfig, workers: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        generate_dataset(config, tmp, workers=workers, progress=False)
        return time.perf_counter() - t


def time_ray(config: DatasetConfig, workers: int, keep: Path | None = None) -> float:
    import ray

    from pack_sim.datagen.ray_engine import generate_dataset_ray

    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            out = keep or Path(tmp)
            t = time.perf_counter()
            generate_dataset_ray(config, out, progress=False)
            return time.perf_counter() - t
    finally:
        ray.shutdown()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def train_rate(data: Path, ranks: int, threads: int, epochs: int, model_cfg: Path) -> float:
    """Global training trials/s of the last epoch (log.csv) of a fresh run with `ranks` processes."""
    with tempfile.TemporaryDirectory() as out:
        args = [str(data), "--out", out, "--epochs", str(epochs), "--threads", str(threads), "--quiet"]
        args += ["--config", str(model_cfg)]
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "GLOO_SOCKET_IFNAME": "lo"}
        if ranks == 1:
            cmd = [str(BIN / "train_affordance"), *args]
        else:
            cmd = [str(BIN / "torchrun"), "--nnodes", "1", "--nproc-per-node", str(ranks)]
            cmd += ["--master-addr", "127.0.0.1", "--master-port", str(free_port())]
            cmd += ["-m", "pack_affordance.cli.train", *args]
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
        if res.returncode != 0:
            raise SystemExit(res.stderr[-3000:])
        rows = list(csv.DictReader(open(Path(out) / "log.csv")))
        return float(rows[-1]["train_trials_per_s"])


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--skip-training", action="store_true")
    args = parser.parse_args()
    config = DatasetConfig(labels="semantic", scenes=args.scenes, shard_size=2)
    trials = args.scenes * config.trials_per_scene
    print(
        f"machine: {machine()}; semantic labels, {args.scenes} scenes x {config.trials_per_scene} trials "
        f"in {config.num_shards} shards, n = {config.n_points}"
    )
    print("| engine | workers | wall s | labelled trials/s | Ray / local |")
    print("|---|---|---|---|---|")
    walls: dict[tuple[str, int], float] = {}
    for workers in (1, 2):
        walls["local", workers] = time_local(config, workers)
        walls["ray", workers] = time_ray(config, workers)
        for engine in ("local", "ray"):
            w = walls[engine, workers]
            ratio = walls["local", workers] / w
            print(f"| {engine} | {workers} | {w:.1f} | {trials / w:.1f} | {ratio:.2f} |", flush=True)
    for engine in ("local", "ray"):
        eff = walls[engine, 1] / (2 * walls[engine, 2])
        print(f"{engine}: 1 -> 2 workers {walls[engine, 1] / walls[engine, 2]:.2f}x, efficiency {eff:.0%}")
    for workers in (1, 2):
        over = walls["ray", workers] / walls["local", workers] - 1
        print(f"Ray overhead at {workers} worker(s): {over:+.1%} of the local wall time")
    if args.skip_training:
        return
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        generate_dataset(config, data, workers=2, progress=False)
        model_cfg = Path(tmp) / "model.yaml"
        model_cfg.write_text(json.dumps({"model": {"scene_points": 2048}, "train": {"batch_scenes": 4}}))
        print("| training | threads per rank | trials/s (epoch 2) | efficiency |")
        print("|---|---|---|---|")
        one_1 = train_rate(data, 1, 1, args.epochs, model_cfg)
        print(f"| 1 rank | 1 | {one_1:.1f} | 100% |", flush=True)
        one_2 = train_rate(data, 1, 2, args.epochs, model_cfg)
        print(f"| 1 rank | 2 | {one_2:.1f} | {one_2 / (2 * one_1):.0%} (of 2 x 1 thread) |", flush=True)
        two = train_rate(data, 2, 1, args.epochs, model_cfg)
        print(f"| 2 ranks (DDP, gloo) | 1 | {two:.1f} | {two / (2 * one_1):.0%} |", flush=True)


if __name__ == "__main__":
    main()
