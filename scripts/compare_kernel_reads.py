#!/usr/bin/env python3
"""One checkpoint's weights with both kernel reads (exact three-nearest and its lattice): where do
their chosen placements differ, on random simulator camera scenes?

Each scene is a box with 0-4 random table 2.1 items (TRAINING_ITEMS), seen by the simulator
camera; the acting item is random too. Both reads score it at yaws 0 and 90 degrees. Printed:
how often the best point is the same, how far apart the two best points are, and the regret of
the lattice's choice under the exact read's heatmap (its best score minus its score at the
lattice's best point).

    .venv/bin/python scripts/compare_kernel_reads.py [--checkpoint developed] [--scenes 40] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np
from tqdm import tqdm

from pack_affordance.inference.predictor import dense_affordance
from pack_affordance.network.checkpoint import load_checkpoint, resolve_checkpoint
from pack_affordance.network.model import with_kernel_lattice
from pack_sim.assets.catalogue import TRAINING_ITEMS


def main() -> None:
    from pack_sim.packing_sim import PackingSim

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--checkpoint", default="developed", help="shipped name or path")
    parser.add_argument(
        "--spacing", type=float, default=None, help="lattice spacing (default: the checkpoint's)"
    )
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model, _ = load_checkpoint(resolve_checkpoint(args.checkpoint))
    spacing = args.spacing or model.config.kernel_lattice
    if not spacing:
        raise SystemExit("the checkpoint reads exactly: give --spacing")
    exact, lattice = with_kernel_lattice(model, 0.0), with_kernel_lattice(model, spacing)
    names = list(TRAINING_ITEMS)
    sim = PackingSim(n_points=10000)
    rng = np.random.default_rng(args.seed)
    same, dist, regret = 0, [], []
    for s in tqdm(range(args.scenes), desc="scenes"):
        items = [str(n) for n in rng.choice(names, size=int(rng.integers(0, 5)), replace=False)]
        sim.reset(int(rng.integers(1_000_000)), items, "semantic")
        scene = sim.observe(seed=s).cloud
        item = sim.item_cloud(str(rng.choice(names)), 10000)
        a, b = (
            dense_affordance(m, scene.xyz, scene.rgb, item.xyz, item.rgb, (0.0, np.pi / 2))
            for m in (exact, lattice)
        )
        same += a.best_index == b.best_index
        dist.append(float(np.linalg.norm(a.best_xyz - b.best_xyz)))
        regret.append(float(a.scores[a.best_index] - a.scores[b.best_index]))
    d = np.array(dist)
    print(
        f"{args.scenes} scenes, lattice {100 * spacing:g} cm: the same best point in {same}; within 1 cm "
        f"{int((d < 0.01).sum())}, 2 cm {int((d < 0.02).sum())}, 5 cm {int((d < 0.05).sum())} (largest "
        f"{d.max():.3f} m); regret under the exact read: median {np.median(regret):.4f}, "
        f"max {max(regret):.4f}"
    )


if __name__ == "__main__":
    main()
