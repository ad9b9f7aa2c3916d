"""train_affordance: train the affordance network on a generated interaction dataset.

train_affordance data/variety --config packages/pack_affordance/config/developed.yaml \
    --out out/train/developed
train_affordance data/variety --labels stability --config packages/pack_affordance/config/baseline.yaml \
    --out out/train/baseline    # the baseline on the same scenes, relabelled by stability
train_affordance data/variety --out /tmp/quick --epochs 1 --max-scenes 64    # a smoke run
train_affordance data/variety --config ... --out out/train/developed --resume  # after an interruption
train_affordance data/variety data/variety_r2 data/mine --out out/train/mine  # several datasets as one
torchrun --nproc-per-node 2 -m pack_affordance.cli.train data/variety --out out/train/ddp  # 2 DDP ranks

The config is YAML with a `model:` section (pack_affordance.network.model.ModelConfig fields) and a
`train:` section (pack_affordance.training.loop.TrainConfig fields, `augment:` nested); command-line
options override it. Writes best.pt, last.pt, log.csv, curves.png and summary.json to --out.
Several datasets train as one: every 10th shard of each is held out for validation.
Under torchrun (any --nnodes, --nproc-per-node) each rank reads its share of the training shards and
trains with DistributedDataParallel (gloo on CPU, NCCL with --device cuda); rank 0 writes --out.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import yaml

from pack_affordance.network.checkpoint import CheckpointError
from pack_affordance.network.model import ModelConfig
from pack_affordance.training import distributed as dist_mod
from pack_affordance.training.data import VALIDATION_EVERY, load_datasets, manifest_digest, split_scenes
from pack_affordance.training.loop import TrainConfig, train
from pack_sim.datagen.dataset import DatasetError, Manifest


def load_config(path: str | None) -> tuple[dict, dict]:
    """(model, train) sections of a YAML config file; ValueError naming the problem."""
    if path is None:
        return {}, {}
    try:
        raw = yaml.safe_load(Path(path).read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"config {path} is not valid YAML: {exc}") from exc
    if not isinstance(raw, dict) or set(raw) - {"model", "train"}:
        raise ValueError(f"config {path} must be a mapping with 'model' and/or 'train' sections")
    model, tr = raw.get("model") or {}, raw.get("train") or {}
    if not isinstance(model, dict) or not isinstance(tr, dict):
        raise ValueError(f"config {path}: 'model' and 'train' must be mappings")
    return model, tr


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="train_affordance", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "dataset", nargs="+", help="dataset folder(s) (with manifest.json), from generate_data"
    )
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--config", default=None, help="YAML config (see packages/pack_affordance/config)")
    parser.add_argument("--features", choices=["xyzrgb", "xyz"], default=None)
    parser.add_argument("--epochs", type=int, default=None)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument(
        "--budget-minutes",
        type=float,
        default=None,
        help="start no epoch that would end past this wall-clock budget (the config's budget_minutes)",
    )
    parser.add_argument("--threads", type=int, default=None, help="torch threads")
    parser.add_argument(
        "--device", default="cpu", help="torch device: cpu, or cuda (the point ops run on both)"
    )
    parser.add_argument("--no-augment", action="store_true", help="turn augmentation off")
    parser.add_argument("--max-scenes", type=int, default=None, help="use at most this many training scenes")
    parser.add_argument(
        "--labels",
        choices=["semantic", "stability"],
        default=None,
        help="recompute the labels from the trials' raw outcomes with today's rule (default: the "
        "dataset's stored labels); --labels stability trains the baseline on the developed model's scenes",
    )
    parser.add_argument("--resume", action="store_true", help="continue from --out/last.pt")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    try:
        model_d, train_d = load_config(args.config)
        if args.features:
            model_d["features"] = args.features
        for key in ("epochs", "seed", "threads", "budget_minutes"):
            if getattr(args, key) is not None:
                train_d[key] = getattr(args, key)
        if args.no_augment:
            train_d.setdefault("augment", {})["enabled"] = False
        model_config = ModelConfig.from_dict(model_d)
        train_config = TrainConfig.from_dict(train_d)
        manifests = [Manifest.load(Path(d)) for d in args.dataset]
        data_info = dataset_info(args.dataset, manifests, args.labels)
        dist = dist_mod.from_environment()
        if dist.active:
            return train_distributed(args, dist, manifests, data_info, model_config, train_config)
        data, scene_shard = load_datasets(args.dataset, progress=not args.quiet, labels=args.labels)
        train_idx, val_idx = split_scenes(scene_shard)
        if args.max_scenes is not None:
            train_idx = train_idx[: args.max_scenes]
            val_idx = val_idx[: max(args.max_scenes // 4, 8)]
        if len(train_idx) == 0 or len(val_idx) == 0:
            raise ValueError(
                f"{' + '.join(args.dataset)} is too small to hold out scenes: it needs at least "
                f"{VALIDATION_EVERY} shards (has {len(set(scene_shard))})"
            )
        summary = train(
            data.subset(train_idx),
            data.subset(val_idx),
            model_config,
            train_config,
            args.out,
            data_info,
            resume=args.resume,
            progress=not args.quiet,
            device=args.device,
        )
    except (DatasetError, CheckpointError, ValueError, TypeError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2))
    return 0


def dataset_info(datasets: list[str], manifests: list[Manifest], labels: str | None = None) -> dict:
    """What a checkpoint was trained on. Several datasets: their manifests' digests in `parts`, and
    one manifest_sha256 over them all (in order), so a checkpoint still names its data by one hash."""
    stored = sorted({m.config.labels for m in manifests})
    if labels is None and len(stored) > 1:
        raise ValueError(
            f"the datasets store different labels ({', '.join(stored)}): pass --labels to relabel them alike"
        )
    parts = [
        {
            "dataset": str(d),
            "manifest_sha256": manifest_digest(d),
            "config_digest": m.config.digest(),
            "code_version": m.code_version,
        }
        for d, m in zip(datasets, manifests)
    ]
    info = {"labels": labels or stored[0], "relabelled": labels is not None}
    if len(parts) == 1:
        return {**parts[0], **info}
    joined = "".join(p["manifest_sha256"] for p in parts).encode()
    return {
        "dataset": " + ".join(p["dataset"] for p in parts),
        **info,
        "manifest_sha256": hashlib.sha256(joined).hexdigest(),
        "parts": parts,
    }


def train_distributed(
    args: argparse.Namespace,
    dist: dist_mod.Dist,
    manifests: list[Manifest],
    data_info: dict,
    model_config: ModelConfig,
    train_config: TrainConfig,
) -> int:
    """One torchrun rank: join the group, load this rank's training shards (and the held-out ones on
    rank 0), train with DDP; only rank 0 prints the summary. With several datasets the ranks share
    out their (dataset, shard) pairs."""
    device = dist_mod.init_process_group(dist, args.device)
    try:
        shards = [(d, s) for d, m in enumerate(manifests) for s in sorted(m.shards)]
        val_shards = [(d, s) for d, s in shards if s % VALIDATION_EVERY == VALIDATION_EVERY - 1]
        held_out = set(val_shards)
        train_shards = [p for p in shards if p not in held_out]
        mine = dist_mod.rank_shards(train_shards, dist.world, dist.rank)
        if not mine or not val_shards:
            raise ValueError(
                f"{' + '.join(args.dataset)}: {len(train_shards)} training and {len(val_shards)} held-out "
                f"shards cannot feed {dist.world} ranks"
            )
        quiet = args.quiet or not dist.is_main

        def load(pairs: list[tuple[int, int]]):
            per = [[s for d, s in pairs if d == k] for k in range(len(manifests))]
            return load_datasets(args.dataset, per, progress=not quiet, labels=args.labels)[0]

        train_set, val_set = load(mine), load(val_shards)
        if args.max_scenes is not None:
            train_set = train_set.subset(np.arange(min(train_set.num_scenes, args.max_scenes // dist.world)))
            val_set = val_set.subset(np.arange(min(val_set.num_scenes, max(args.max_scenes // 4, 8))))
        summary = train(
            train_set,
            val_set,
            model_config,
            train_config,
            args.out,
            data_info,
            resume=args.resume,
            progress=not quiet,
            device=device,
            dist=dist,
        )
    finally:
        dist_mod.destroy_process_group()
    if dist.is_main:
        print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
