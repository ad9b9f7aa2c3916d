"""torch.distributed for training: the process group torchrun describes, and each rank's share.

Why a module of its own: one process stays the default and never imports torch.distributed's
process-group machinery; under torchrun (WORLD_SIZE > 1 in the environment) train_affordance joins
the group (gloo on CPU, NCCL on GPUs) and wraps the model in DistributedDataParallel.

Data parallel over scenes: rank r reads only its share of the training shards (every world-th
one), draws its part of each global batch (batch_scenes // world scenes) from them, and the
gradients are averaged by DDP. The loss of each part is normalised by the weight of the whole
global batch, so a step of `world` ranks is the step one process takes when it accumulates the same
`world` parts (BatchNorm statistics are per part, as with any DDP run without SyncBatchNorm).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

ShardKey = TypeVar("ShardKey", int, tuple[int, int])


@dataclass(frozen=True)
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1


def from_environment() -> Dist:
    """The rank torchrun gave this process (RANK, WORLD_SIZE, LOCAL_RANK), or one process."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    return Dist(int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", "0")))


def init_process_group(dist: Dist, device: str) -> str:
    """Join torchrun's group; returns the device this rank trains on (cuda:LOCAL_RANK for NCCL)."""
    import torch
    import torch.distributed as td

    if not dist.active or td.is_initialized():
        return device
    if device.startswith("cuda") and torch.cuda.is_available():
        torch.cuda.set_device(dist.local_rank)
        td.init_process_group("nccl")
        return f"cuda:{dist.local_rank}"
    td.init_process_group("gloo")
    return device


def destroy_process_group() -> None:
    import torch.distributed as td

    if td.is_initialized():
        td.destroy_process_group()


def barrier() -> None:
    import torch.distributed as td

    if td.is_initialized():
        td.barrier()


def all_reduce_sum(value: float, device) -> float:
    """Sum of `value` over the ranks (itself when there is no group)."""
    import torch
    import torch.distributed as td

    if not td.is_initialized():
        return value
    t = torch.tensor([value], dtype=torch.float64, device=device)
    td.all_reduce(t)
    return float(t.item())


def rank_shards(train_shards: list[ShardKey], world: int, rank: int) -> list[ShardKey]:
    """Rank r's share of the training shards (shard indices, or (dataset, shard) pairs): every
    world-th one, starting at r."""
    return sorted(train_shards)[rank::world]


def epoch_plan(
    scenes_per_rank: list[int], batch_scenes: int, seed: int, epoch: int
) -> list[list[np.ndarray]]:
    """Steps of one epoch: for each step, each rank's local scene indices, seeded by (seed, epoch,
    rank) so every rank (or one process playing them all) knows the whole plan. All ranks take the
    same number of steps (the least any rank can fill); a rank's leftover scenes wait for another
    epoch's permutation."""
    world = len(scenes_per_rank)
    part = max(batch_scenes // world, 1)
    orders = [
        np.random.default_rng([seed, epoch, 7, r]).permutation(n) for r, n in enumerate(scenes_per_rank)
    ]
    steps = min(-(-n // part) for n in scenes_per_rank)
    return [[o[i * part : (i + 1) * part] for o in orders] for i in range(steps)]


def all_gather_int(value: int, dist: Dist, device) -> list[int]:
    """Every rank's `value`, in rank order."""
    import torch
    import torch.distributed as td

    t = torch.zeros(dist.world, dtype=torch.float64, device=device)
    t[dist.rank] = value
    td.all_reduce(t)
    return [int(v) for v in t.tolist()]
