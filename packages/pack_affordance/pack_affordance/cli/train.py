"""train_affordance: train the affordance network on a generated interaction dataset.

train_affordance data/semantic --config packages/pack_affordance/config/developed.yaml \
    --out out/train/developed
train_affordance data/stability --config packages/pack_affordance/config/baseline.yaml \
    --out out/train/baseline
train_affordance data/semantic --out /tmp/quick --epochs 1 --max-scenes 64    # a smoke run
train_affordance data/semantic --config ... --out out/train/developed --resume  # after an interruption

The config is YAML with a `model:` section (pack_affordance.model.ModelConfig fields) and a
`train:` section (pack_affordance.training.TrainConfig fields, `augment:` nested); command-line
options override it. Writes best.pt, last.pt, log.csv, curves.png and summary.json to --out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

from pack_affordance.checkpoint import CheckpointError
from pack_affordance.model import ModelConfig
from pack_affordance.training import TrainConfig, train
from pack_affordance.training_data import load_dataset, manifest_digest, split_scenes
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
        data, scene_shard = load_dataset(args.dataset, progress=not args.quiet)
        train_idx, val_idx = split_scenes(scene_shard)
        if args.max_scenes is not None:
            train_idx = train_idx[: args.max_scenes]
            val_idx = val_idx[: max(args.max_scenes // 4, 8)]
        if len(train_idx) == 0 or len(val_idx) == 0:
            raise ValueError(
                f"{args.dataset} is too small to hold out scenes: it needs at least 10 shards "
                f"(has {len(set(scene_shard))})"
            )
        data_info = {
            "dataset": str(args.dataset),
            "labels": manifest.config.labels,
            "manifest_sha256": manifest_digest(args.dataset),
            "config_digest": manifest.config.digest(),
            "code_version": manifest.code_version,
        }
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


if __name__ == "__main__":
    raise SystemExit(main())
