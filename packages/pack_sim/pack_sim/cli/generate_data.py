"""generate_data: simulate placement trials and write a sharded, resumable interaction dataset.

    generate_data --labels semantic  --scenes 500 --trials 16 --workers 2 --out data/semantic
    generate_data --labels stability --scenes 500 --trials 16 --workers 2 --out data/stability
    generate_data --labels semantic --variety --order-fraction 0.3 --proposal-fraction 0.5 \
        --scenes 4000 --workers 2 --out data/variety

semantic: rule-built scenes (thesis 2.2), label = stable AND plausible (the developed model).
stability: randomly filled scenes, label = stable (the O2O-Afford baseline).
--variety / --order-fraction / --proposal-fraction: data whose classes geometry carries (item
variants), with order prefixes and drops aimed where the rule can accept them; train the baseline
on the same data with train_affordance --labels stability.
Rerunning the same command resumes a killed run. On a cluster, run one task per shard with
--shards K (same folder, same options), then the plain command once to adopt them into the manifest;
or let Ray do that: one Ray task per shard on a running cluster (the folder on storage every node sees):

    generate_data --labels semantic --scenes 5000 --engine ray --address auto --out /shared/data/semantic
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from pack_sim.cli.common import USER_ERRORS
from pack_sim.datagen.dataset import DatasetConfig, DatasetError


def parse_shards(text: str | None) -> list[int] | None:
    if text is None:
        return None
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
    return out


def packer_tag(checkpoint: str) -> str:
    """The --order-packer checkpoint as the dataset records it (path and sha256 prefix)."""
    if not checkpoint:
        return ""
    from pack_sim.datagen.order_packers import order_packer_class

    return order_packer_class().tag(checkpoint)


def catalogue_pool(catalogue: str, variety: bool = False) -> dict:
    """With a catalogue file: the file (absolute, the workers may start elsewhere) and a pool of the
    training items plus the file's own items."""
    from pack_sim.assets.catalogue import CATALOGUE, TRAINING_FAMILIES, TRAINING_ITEMS

    base = {"variety": True, "pool": TRAINING_FAMILIES} if variety else {"pool": TRAINING_ITEMS}
    if not catalogue:
        return base if variety else {}
    from pack_sim.assets.mesh_items import load_catalogue_file

    path = str(Path(catalogue).resolve())
    own = tuple(n for n in load_catalogue_file(path) if n not in CATALOGUE)
    return base | {"catalogue": path, "pool": base["pool"] + own}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="generate_data", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    d = DatasetConfig()
    parser.add_argument("--labels", choices=["semantic", "stability"], required=True)
    parser.add_argument("--out", required=True, help="dataset folder (created; resumed if it exists)")
    parser.add_argument("--scenes", type=int, default=d.scenes)
    parser.add_argument(
        "--trials", type=int, default=d.trials_per_scene, help="placement trials per scene (K)"
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="parallel worker processes, one SAPIEN scene each"
    )
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--shard-size", type=int, default=d.shard_size, help="scenes per shard")
    parser.add_argument("--points", type=int, default=d.n_points, help="scene cloud size n")
    parser.add_argument("--item-points", type=int, default=d.m_points, help="item cloud size m")
    parser.add_argument(
        "--catalogue",
        default="",
        help="YAML file of your own items: they join the training items in the scenes and as acting items",
    )
    parser.add_argument(
        "--empty-fraction",
        type=float,
        default=d.empty_fraction,
        help="share of empty-box scenes (first item of an order)",
    )
    parser.add_argument(
        "--ycb-root",
        default="",
        help="folder with real YCB models (NNN_name/google_16k/textured.obj), also where a catalogue's "
        "ycb: items are; every worker must see it at the same path (default: generated meshes)",
    )
    parser.add_argument(
        "--variety",
        action="store_true",
        help="items as variants of every training family (sizes, colours and textures drawn "
        "independently of the class, pack_sim.assets.variants), so geometry carries the class",
    )
    parser.add_argument(
        "--order-fraction",
        type=float,
        default=d.order_fraction,
        help="share of scenes that are the first 1-9 items of an order, packed in order by the rule planner",
    )
    parser.add_argument(
        "--proposal-fraction",
        type=float,
        default=d.proposal_fraction,
        help="share of trials aimed at places the rule can accept (corners, beside the own class, "
        "far from the other, on stackable tops) instead of uniform points",
    )
    parser.add_argument(
        "--order-packer",
        default="",
        metavar="CHECKPOINT",
        help="a checkpoint ('developed' or a path) that packs --order-model-share of the order prefixes "
        "through the cell's placement loop, so its own mistakes are in the data (default: the rule planner)",
    )
    parser.add_argument("--order-model-share", type=float, default=d.order_model_share)
    parser.add_argument("--shards", default=None, help="cluster task: only these shards, e.g. 3 or 0-7,12")
    parser.add_argument(
        "--engine",
        choices=["local", "ray"],
        default="local",
        help="local: a process pool of --workers; ray: one Ray task per shard (needs the ray package)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="--engine ray: the cluster to join (auto, HOST:6379); default: a local Ray with --workers CPUs",
    )
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        from pack_sim.datagen.generator import generate_dataset

        config = DatasetConfig(
            labels=args.labels,
            scenes=args.scenes,
            trials_per_scene=args.trials,
            shard_size=args.shard_size,
            n_points=args.points,
            m_points=args.item_points,
            seed=args.seed,
            empty_fraction=args.empty_fraction,
            order_fraction=args.order_fraction,
            proposal_fraction=args.proposal_fraction,
            ycb_root=str(Path(args.ycb_root).resolve()) if args.ycb_root else "",
            order_packer=packer_tag(args.order_packer),
            order_model_share=args.order_model_share,
            **catalogue_pool(args.catalogue, args.variety),
        )
        t0 = time.perf_counter()
        if args.engine == "ray":
            if args.shards is not None:
                raise DatasetError("--shards is for hand-run cluster tasks; --engine ray schedules them")
            from pack_sim.datagen.ray_engine import generate_dataset_ray

            manifest = generate_dataset_ray(
                config, args.out, args.address, args.workers, not args.no_progress
            )
        else:
            manifest = generate_dataset(
                config, args.out, args.workers, not args.no_progress, parse_shards(args.shards)
            )
        elapsed = time.perf_counter() - t0
    except (DatasetError, *USER_ERRORS) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = manifest.to_dict()
    report = {
        "out": args.out,
        "complete": summary["complete"],
        "totals": summary["totals"],
        "wall_time_s": round(elapsed, 1),
        "code_version": summary["code_version"],
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
