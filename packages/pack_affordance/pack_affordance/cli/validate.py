"""validate_affordance: a checkpoint's metrics on a dataset's held-out scenes, overall and per item.

validate_affordance data/variety --checkpoint developed
validate_affordance data/variety --checkpoint baseline --json > metrics.json   # its stability labels
validate_affordance data/variety --checkpoint out/train/developed/best.pt --all-scenes

The held-out scenes are the ones training never sees (every 10th shard); --all-scenes scores
every scene instead (e.g. a dataset generated only for testing). Trials are scored exactly as
in validation during training: no augmentation, fixed point subsets.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from pack_affordance.inference.predictor import compile_head
from pack_affordance.network.checkpoint import CheckpointError, load_checkpoint, resolve_checkpoint
from pack_affordance.training.data import load_dataset, split_scenes
from pack_affordance.training.loop import evaluate
from pack_affordance.training.metrics import binary_metrics
from pack_sim.assets.catalogue import family_of
from pack_sim.datagen.dataset import DatasetError


def validate(
    dataset: str,
    checkpoint: str,
    all_scenes: bool = False,
    progress: bool = True,
    compile: bool = False,
    labels: str | None = None,
) -> dict:
    """``labels``: relabel the trials (see training_data.load_dataset); default: as the checkpoint
    was trained (a baseline trained with --labels stability is validated on stability labels)."""
    model, info = load_checkpoint(resolve_checkpoint(checkpoint))
    if compile:
        compile_head(model)
    trained = info.get("data") or {}
    labels = labels or (trained.get("labels") if trained.get("relabelled") else None)
    data, shard = load_dataset(dataset, progress=progress, labels=labels)
    scenes = np.arange(data.num_scenes) if all_scenes else split_scenes(shard)[1]
    subset = data.subset(scenes)
    metrics, scores, labels = evaluate(model, subset, 8, seed=0, progress=progress)
    threshold = info.get("threshold")
    item_of_trial = subset.scene_item[subset.trial_scene]
    order = np.concatenate([subset.trials_of(s) for s in range(subset.num_scenes)])
    per_item = {}
    families = np.array([family_of(n) for n in subset.item_names])  # variants count with their family
    for name in sorted(set(families)):
        sel = np.isin(item_of_trial[order], np.flatnonzero(families == name))
        if sel.any():
            m = binary_metrics(scores[sel], labels[sel])
            per_item[name] = {key: round(m[key], 4) for key in ("count", "positive_rate", "f1", "ap")}
            if threshold is not None:
                per_item[name]["f1_at_threshold"] = round(
                    binary_metrics(scores[sel], labels[sel], threshold)["f1"], 4
                )
    decide = 0.5 if threshold is None else threshold
    clause = subset.clause[order]
    per_clause = {}
    for c in sorted(set(clause.tolist())):
        sel = clause == c
        pred, y = scores[sel] >= decide, labels[sel]
        per_clause[c] = {
            "count": int(sel.sum()),
            "positives": int(y.sum()),
            "true_positives": int((pred & y).sum()),
            "false_positives": int((pred & ~y).sum()),
            "false_negatives": int((~pred & y).sum()),
        }
    return {
        "checkpoint": str(resolve_checkpoint(checkpoint)),
        "trained_on": info.get("data", {}),
        "dataset": dataset,
        "scenes": int(len(scenes)),
        "overall": rounded(metrics),
        "threshold": threshold,
        "overall_at_threshold": None
        if threshold is None
        else rounded(binary_metrics(scores, labels, threshold)),
        "per_item": per_item,
        "per_clause": per_clause,  # at the operating threshold (0.5 without one)
    }


def rounded(metrics: dict) -> dict:
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in metrics.items()}


def format_report(r: dict) -> str:
    o = r["overall"]
    lines = [
        f"{r['checkpoint']} on {r['dataset']} ({r['scenes']} scenes, {o['count']} trials, "
        f"{100 * o['positive_rate']:.1f}% positive)",
        f"accuracy {o['accuracy']:.3f}  precision {o['precision']:.3f}  recall {o['recall']:.3f}  "
        f"F1 {o['f1']:.3f}  AP {o['ap']:.3f}  at threshold 0.5",
    ]
    t = r["overall_at_threshold"]
    if t is not None:
        lines.append(
            f"at the operating threshold {r['threshold']:.3f} (fitted on the training scenes): precision "
            f"{t['precision']:.3f}  recall {t['recall']:.3f}  F1 {t['f1']:.3f}"
        )
    lines.append(f"{'item':18s} {'trials':>6s} {'pos%':>6s} {'F1@0.5':>7s} {'F1@thr':>7s} {'AP':>6s}")
    for name, m in r["per_item"].items():
        lines.append(
            f"{name:18s} {m['count']:6d} {100 * m['positive_rate']:6.1f} {m['f1']:7.3f} "
            f"{m.get('f1_at_threshold', float('nan')):7.3f} {m['ap']:6.3f}"
        )
    decide = 0.5 if r["threshold"] is None else r["threshold"]
    lines.append(
        f"{'rule clause':18s} {'trials':>6s} {'pos':>5s} {'TP':>5s} {'FP':>5s} {'FN':>5s}  (at {decide:.3f})"
    )
    for name, c in r["per_clause"].items():
        lines.append(
            f"{name:18s} {c['count']:6d} {c['positives']:5d} {c['true_positives']:5d} "
            f"{c['false_positives']:5d} {c['false_negatives']:5d}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="validate_affordance", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("dataset")
    parser.add_argument("--checkpoint", default="developed", help="'developed', 'baseline' or a path")
    parser.add_argument("--all-scenes", action="store_true", help="score every scene, not just held-out ones")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument(
        "--labels",
        choices=["semantic", "stability"],
        default=None,
        help="relabel the trials with today's rule (default: the labels the checkpoint was trained on)",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="torch.compile the kernel head (opt-in: slow first call; cache in TORCHINDUCTOR_CACHE_DIR, "
        "default /tmp/torchinductor_$USER)",
    )
    args = parser.parse_args(argv)
    try:
        report = validate(
            args.dataset, args.checkpoint, args.all_scenes, not args.json, args.compile, args.labels
        )
    except (DatasetError, CheckpointError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
