"""Ablation: does the query position in the kernel MLP (ModelConfig.kernel_query) sharpen the corner?

    python scripts/ablate_kernel_query.py --epochs 6 --out out/ablation data/variety data/variety_r2

Trains the developed configuration with and without `kernel_query` on the empty-box scenes of the
given datasets (same seed, same epochs; every 10th shard validates), then puts 8 training items
into a fresh simulated empty box with each model: where the best point leaves the item's footprint
(the farther wall gap at the aimed pose; the rule's corner allows 3 cm), and the highest query
score per farther-gap band (does the score fall off at the 3 cm edge?). Writes ablation.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from pack_affordance.cli.train import load_config
from pack_affordance.inference.predictor import dense_affordance
from pack_affordance.network.checkpoint import load_checkpoint
from pack_affordance.network.model import ModelConfig
from pack_affordance.training.data import TrialSet, load_datasets, split_scenes
from pack_affordance.training.loop import TrainConfig, train
from pack_sim.geometry import wall_gaps
from pack_sim.packing_sim import PackingSim

ITEMS = ("chips_can", "cracker_box", "apple", "sugar_box", "banana", "bleach_cleanser", "peach", "tuna_can")
BANDS = np.array([-0.02, 0.0, 0.01, 0.02, 0.03, 0.04, 0.06, 0.1])  # farther wall gap (m)


def empty_box_scenes(trials: TrialSet) -> np.ndarray:
    """Scenes judged by the corner clause alone: the rule's verdict for a first item."""
    clauses = [set(trials.clause[trials.trials_of(s)]) for s in range(trials.num_scenes)]
    return np.array([s for s, c in enumerate(clauses) if "corner" in c and c <= {"corner", "unstable"}], int)


def corner_check(model, sim: PackingSim, seed: int) -> dict:
    """Each item's best point in an empty box: its farther wall gap, and the score per gap band."""
    sim.reset(seed=seed, items=[])
    cloud = sim.observe(seed=seed, instances=False).cloud
    box, gaps, profiles = sim.world.box, [], []
    for name in ITEMS:
        spec = sim.library.spec(name)
        item = sim.item_cloud(name, 10000)
        hm = dense_affordance(model, cloud.xyz, cloud.rgb, item.xyz, item.rgb, (0.0, np.pi / 2), seed=0)
        best = int(np.argmax(hm.scores))
        gaps.append(max(wall_gaps(cloud.xyz[best], spec.size, float(hm.yaws[hm.yaw_index[best]]), box)))
        queries = cloud.xyz[hm.query_index]
        band_gap = np.array(
            [np.maximum(*wall_gaps(queries[:, :2].T, spec.size, float(y), box)) for y in hm.yaws]
        )
        profiles.append(
            [
                float(hm.query_scores[m].max()) if (m := (band_gap >= a) & (band_gap < b)).any() else np.nan
                for a, b in zip(BANDS[:-1], BANDS[1:])
            ]
        )
    return {
        "gaps_cm": [round(100 * float(g), 2) for g in gaps],
        "median_gap_cm": round(100 * float(np.median(gaps)), 2),
        "within_3cm": int(sum(g <= 0.03 for g in gaps)),
        "max_score_per_band": np.nanmean(profiles, 0).round(3).tolist(),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--out", default="out/ablation")
    ap.add_argument("--config", default="packages/pack_affordance/config/developed.yaml")
    ap.add_argument("--seed", type=int, default=123, help="the simulated empty box checked afterwards")
    args = ap.parse_args()
    out = Path(args.out)
    model_d, train_d = load_config(args.config)
    trials, shard = load_datasets(args.datasets, progress=False)
    train_idx, val_idx = (np.intersect1d(s, empty_box_scenes(trials)) for s in split_scenes(shard))
    print(f"empty-box scenes: {len(train_idx)} train, {len(val_idx)} validation", flush=True)
    sim, results = PackingSim(n_points=10000), {}
    for kernel_query in (False, True):
        run = out / f"kernel_query_{kernel_query}"
        t = time.perf_counter()
        summary = train(
            trials.subset(train_idx),
            trials.subset(val_idx),
            ModelConfig.from_dict({**model_d, "kernel_query": kernel_query}),
            TrainConfig.from_dict({**train_d, "epochs": args.epochs}),
            run,
            {"labels": "semantic", "datasets": args.datasets, "subset": "empty boxes"},
        )
        model, _info = load_checkpoint(run / "best.pt")
        v = summary["validation"]
        results[f"kernel_query={kernel_query}"] = corner_check(model, sim, args.seed) | {
            "validation": {k: v[k] for k in ("ap", "loss", "best_f1")},
            "best_epoch": summary["best_epoch"],
            "train_s": round(time.perf_counter() - t),
        }
        print(json.dumps(results[f"kernel_query={kernel_query}"]), flush=True)
    print("bands (cm):", (100 * BANDS).round(1).tolist())
    tmp = out / "ablation.json.tmp"
    tmp.write_text(json.dumps(results | {"bands_cm": (100 * BANDS).round(1).tolist()}, indent=1))
    tmp.replace(out / "ablation.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
