"""train_affordance: train the affordance network on a generated interaction dataset.

train_affordance data/variety --config packages/pack_affordance/config/developed.yaml \
    --out out/train/developed
train_affordance data/variety --labels stability --config packages/pack_affordance/config/baseline.yaml \
    --out out/train/baseline    # the baseline on the same scenes, relabelled by stability
train_affordance data/variety --out /tmp/quick --epochs 1 --max-scenes 64    # a smoke run
train_affordance data/variety --config ... --out out/train/developed --resume  # after an interruption
torchrun --nproc-per-node 2 -m pack_affordance.cli.train data/variety --out out/train/ddp  # 2 DDP ranks

The config is YAML with a `model:` section (pack_affordance.model.ModelConfig fields) and a
`train:` section (pack_affordance.training.TrainConfig fields, `augment:` nested); command-line
options override it. Writes best.pt, last.pt, log.csv, curves.png and summary.json to --out.
Under torchrun (any --nnodes, --nproc-per-node) each rank reads its share of the training shards and
trains with DistributedDataParallel (gloo on CPU, NCCL with --device cuda); rank 0 writes --out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

from pack_affordance import distributed as dist_mod
from pack_affordance.checkpoint import CheckpointError
from pack_affordance.model import ModelConfig
from pack_affordance.training import TrainConfig, train
from pack_affordance.training_data import VALIDATION_EVERY, load_dataset, manifest_digest, split_scenes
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
    parser.add_argument("dataset", help="dataset folder (with manifest.json), from generate_data")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--config", default=None, help="YAML config (see packages/pack_affordance/config)")
    parser.add_argument("--features", choices=["xyzrgb", "xyz"], default=None)
    parser.add_argument("--epochs", type=int, default=None)
    parser.add_argument("--seed", type=int, default=None)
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
        for key in ("epochs", "seed", "threads"):
            if getattr(args, key) is not None:
                train_d[key] = getattr(args, key)
        if args.no_augment:
            train_d.setdefault("augment", {})["enabled"] = False
        model_config = ModelConfig.from_dict(model_d)
        train_config = TrainConfig.from_dict(train_d)
        manifest = Manifest.load(Path(args.dataset))
        dist = dist_mod.from_environment()
        if dist.active:
            return train_distributed(args, dist, manifest, model_config, train_config)
        data, scene_shard = load_dataset(args.dataset, progress=not args.quiet, labels=args.labels)
        train_idx, val_idx = split_scenes(scene_shard)
        if args.max_scenes is not None:
            train_idx = train_idx[: args.max_scenes]
            val_idx = val_idx[: max(args.max_scenes // 4, 8)]
        if len(train_idx) == 0 or len(val_idx) == 0:
            raise ValueError(
                f"{args.dataset} is too small to hold out scenes: it needs at least 10 shards "
                f"(has {len(set(scene_shard))})"
            )
        data_info = dataset_info(args.dataset, manifest, args.labels)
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


def dataset_info(dataset: str, manifest: Manifest, labels: str | None = None) -> dict:
    return {
        "dataset": str(dataset),
        "labels": labels or manifest.config.labels,
        "relabelled": labels is not None,
        "manifest_sha256": manifest_digest(dataset),
        "config_digest": manifest.config.digest(),
        "code_version": manifest.code_version,
    }


def train_distributed(
    args: argparse.Namespace,
    dist: dist_mod.Dist,
    manifest: Manifest,
    model_config: ModelConfig,
    train_config: TrainConfig,
) -> int:
    """One torchrun rank: join the group, load this rank's training shards (and the held-out ones on
    rank 0), train with DDP; only rank 0 prints the summary."""
    device = dist_mod.init_process_group(dist, args.device)
    try:
        shards = sorted(manifest.shards)
        val_shards = [s for s in shards if s % VALIDATION_EVERY == VALIDATION_EVERY - 1]
        train_shards = [s for s in shards if s not in set(val_shards)]
        mine = dist_mod.rank_shards(train_shards, dist.world, dist.rank)
        if not mine or not val_shards:
            raise ValueError(
                f"{args.dataset}: {len(train_shards)} training and {len(val_shards)} held-out shards "
                f"cannot feed {dist.world} ranks"
            )
        quiet = args.quiet or not dist.is_main
        train_set, _ = load_dataset(args.dataset, mine, progress=not quiet, labels=args.labels)
        val_set, _ = load_dataset(args.dataset, val_shards, progress=not quiet, labels=args.labels)
        if args.max_scenes is not None:
            train_set = train_set.subset(np.arange(min(train_set.num_scenes, args.max_scenes // dist.world)))
            val_set = val_set.subset(np.arange(min(val_set.num_scenes, max(args.max_scenes // 4, 8))))
        summary = train(
            train_set,
            val_set,
            model_config,
            train_config,
            args.out,
            dataset_info(args.dataset, manifest, args.labels),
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
