"""predict_affordance: score a saved scene cloud for placing an item; heatmap, best position, figure.

predict_affordance out/demo/scene.npz --item apple --out out/predict
predict_affordance scene.npz --item-cloud my_item.npz --checkpoint out/train/developed/best.pt --out out/p
predict_affordance scene.npz --item sugar_box --yaws 0,90 --checkpoint baseline --out out/p_baseline

Scene and item clouds are pack_msgs_py cloud files (.npz, box frame; build_scene writes scenes, and
an item cloud has its origin at its bottom centre). --item takes a catalogue name and samples the
item's complete cloud. Writes heatmap.npz (per-point scores), best.json (best and top-k positions)
and heatmap.png (the scene from above coloured by affordance, the best point starred).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from pack_affordance.cli import add_box_turns_option
from pack_affordance.inference.heatmap_figure import save_heatmap_png
from pack_affordance.inference.predictor import AffordancePredictor, CloudInputError
from pack_affordance.network.checkpoint import CheckpointError, resolve_checkpoint
from pack_msgs_py.cloud_files import CloudFileError, atomic_write, load_cloud
from pack_sim.assets.catalogue import UnknownItemError


def parse_yaws(text: str) -> tuple[float, ...]:
    """Comma-separated degrees -> radians."""
    try:
        yaws = tuple(np.radians(float(t)) for t in text.split(",") if t.strip())
    except ValueError as exc:
        raise ValueError(f"--yaws must be comma-separated degrees, got {text!r}") from exc
    if not yaws:
        raise ValueError("--yaws needs at least one angle")
    return yaws


def item_arrays(args: argparse.Namespace) -> tuple[str, np.ndarray, np.ndarray]:
    if args.item_cloud:
        cloud = load_cloud(args.item_cloud)
        return Path(args.item_cloud).stem, cloud.xyz, cloud.rgb
    from pack_sim.assets.item_cloud import item_cloud
    from pack_sim.assets.item_library import ItemLibrary

    library = ItemLibrary.from_files(args.catalogue, args.ycb_root)
    cloud = item_cloud(args.item, args.item_points, seed=0, library=library)
    return args.item, cloud.xyz, cloud.rgb


def run(args: argparse.Namespace) -> dict:
    out = Path(args.out)
    scene = load_cloud(args.scene)
    name, ixyz, irgb = item_arrays(args)
    path = resolve_checkpoint(args.checkpoint)
    predictor = AffordancePredictor(
        path, threads=args.threads, compile=args.compile, box_turns=args.box_turns
    )
    t0 = time.perf_counter()
    heatmap = predictor.predict(scene.xyz, scene.rgb, ixyz, irgb, parse_yaws(args.yaws), seed=args.seed)
    seconds = time.perf_counter() - t0
    result = {
        "scene": str(args.scene),
        "item": name,
        "checkpoint": str(path),
        "features": predictor.features,
        "box_turns": args.box_turns,
        "points": len(scene.xyz),
        "inference_s": round(seconds, 3),
        **heatmap.best_json(args.top_k),
    }
    heatmap.save_npz(out / "heatmap.npz")
    text = json.dumps(result, indent=2)
    atomic_write(out / "best.json", lambda tmp: tmp.write_text(text + "\n"))
    save_heatmap_png(
        out / "heatmap.png",
        heatmap,
        scene.rgb,
        title=f"{name} into {Path(args.scene).name} ({path.stem}, {predictor.features})",
        top_k=args.top_k,
    )
    result["files"] = {
        k: str(out / f)
        for k, f in (("heatmap", "heatmap.npz"), ("best", "best.json"), ("png", "heatmap.png"))
    }
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="predict_affordance", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("scene", help="scene cloud file (.npz, box frame)")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--item", help="catalogue item name (its complete cloud is sampled)")
    what.add_argument("--item-cloud", help="item cloud file (.npz, origin at the item's bottom centre)")
    parser.add_argument(
        "--checkpoint", default="developed", help="'developed', 'baseline' or a checkpoint path"
    )
    parser.add_argument("--out", default="out/predict", help="output folder")
    parser.add_argument(
        "--yaws", default="0", help="item yaws to score, degrees, comma-separated (e.g. 0,90)"
    )
    parser.add_argument("--top-k", type=int, default=5, help="distinct best positions to report")
    parser.add_argument("--item-points", type=int, default=10000, help="points sampled on a catalogue item")
    parser.add_argument("--catalogue", default=None, help="YAML file of your own items (--item may be one)")
    parser.add_argument("--ycb-root", default=None, help="folder with real YCB models for --item")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch threads")
    parser.add_argument(
        "--compile",
        action="store_true",
        help="torch.compile the kernel head (opt-in: slow first call; cache in TORCHINDUCTOR_CACHE_DIR, "
        "default /tmp/torchinductor_$USER)",
    )
    add_box_turns_option(parser)
    args = parser.parse_args(argv)
    try:
        result = run(args)
    except (
        CloudFileError,
        CloudInputError,
        CheckpointError,
        UnknownItemError,
        ValueError,
        FileNotFoundError,
    ) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
