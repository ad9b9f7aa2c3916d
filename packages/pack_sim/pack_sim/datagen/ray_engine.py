"""Data generation on a Ray cluster: one Ray task per shard, written into a folder every node sees.

Why Ray: shards are independent, seeded tasks (see generator.py), so a cluster scheduler with
retries does the fan-out; this module only says what a task is. Each task needs one CPU and builds
(once per Ray worker process, reused by later tasks on that worker) one SAPIEN scene. A task writes
its shard with write_generated_shard (same bytes as the local path, atomic rename), so a task killed
mid-write leaves only a `.shard_*` temporary that is never adopted; Ray retries tasks whose worker
or node died. The driver adopts finished shards into the manifest as they complete.

`out` must be storage that every node mounts at the same path (NFS, a cluster filesystem); on one
machine any folder is. Ray is imported only here, so the default (local pool) path never loads it.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from tqdm import tqdm

from pack_sim.datagen.dataset import DatasetConfig, Manifest, ShardRecord
from pack_sim.datagen.generator import (
    WORKER_THREAD_VARS,
    ShardGenerator,
    open_manifest,
    recover_shards,
    valid_shard_on_disk,
    write_generated_shard,
)

TASK_NAME = "pack_sim_generate_shard"  # the Ray worker's process title while a task runs: ray::<this>
MAX_RETRIES = 5  # Ray retries of a task whose worker process or node died

_GENERATOR: tuple[str, ShardGenerator] | None = None  # per Ray worker process: (config digest, scene)


def _generator_for(config: DatasetConfig) -> ShardGenerator:
    """One SAPIEN scene per worker process, reused across its tasks (its renderer costs seconds)."""
    global _GENERATOR
    if _GENERATOR is None or _GENERATOR[0] != config.digest():
        _GENERATOR = (config.digest(), ShardGenerator(config))
    return _GENERATOR[1]


def generate_shard_task(config_dict: dict, out: str, shard: int) -> ShardRecord:
    """Body of one Ray task: write shard `shard` into `out` (skipped if a valid one is there already,
    e.g. a retry after the first attempt had finished writing)."""
    config = DatasetConfig.from_dict(config_dict)
    done = valid_shard_on_disk(Path(out), config, shard)
    if done is not None:
        return done
    return write_generated_shard(Path(out), _generator_for(config), shard)


def _remote(ray):
    """The task as a Ray remote function (built lazily: importing this module does not import ray)."""
    env = {k: os.environ.get(k, "1") for k in WORKER_THREAD_VARS}  # one thread of each kind per task
    fn = generate_shard_task
    return ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(fn).options(
        name=TASK_NAME, runtime_env={"env_vars": env}
    )


def init_ray(address: str | None, num_cpus: int | None):
    """Connect to the cluster at `address` (or start a local one with `num_cpus`); returns (ray, owned)."""
    import ray

    if ray.is_initialized():
        return ray, False
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    return ray, True


def generate_dataset_ray(
    config: DatasetConfig,
    out: str | Path,
    address: str | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> Manifest:
    """Generate (or finish) the dataset in `out` with one Ray task per missing shard.

    `address`: a running cluster ("auto", "HOST:6379"); without it a local Ray instance with
    `workers` CPUs is started. Resume is the local path's: complete shards are adopted and skipped."""
    out = Path(out).resolve()
    manifest = open_manifest(out, config)
    todo = recover_shards(out, manifest)
    bar = tqdm(total=len(todo), unit="shard", disable=not progress, dynamic_ncols=True, desc="ray shards")
    if not todo:
        bar.close()
        return manifest
    ray, owned = init_ray(address, workers)
    try:
        task = _remote(ray)
        pending = [task.remote(config.to_dict(), str(out), s) for s in todo]
        t0, trials = time.perf_counter(), 0
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            for ref in done:
                rec: ShardRecord = ray.get(ref)
                manifest.shards[rec.index] = rec
                manifest.save(out)
                trials += rec.trials
                bar.set_postfix(trials_s=f"{trials / (time.perf_counter() - t0):.1f}", refresh=False)
                bar.update(1)
    finally:
        bar.close()
        if owned:
            ray.shutdown()
    for tmp in out.glob(".shard_*"):  # temporaries of attempts that died (every task is done now)
        tmp.unlink(missing_ok=True)
    return manifest
