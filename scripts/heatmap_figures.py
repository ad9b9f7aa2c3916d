#!/usr/bin/env python3
"""Draw docs/figures/heatmap_chips_can_{developed,baseline}.png with the shipped checkpoints.

The scene is the thesis order's first four items packed in order by the rule (build_scene --mode
order: sugar box, apple, bleach cleanser, pudding box); each shipped model scores it for a chips
can (hard, not stackable), through predict_affordance, as a user would. Rerun after shipping new
checkpoints so the figures show them.

    .venv/bin/python scripts/heatmap_figures.py [--out out/heatmaps]
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from pack_affordance.cli.predict import main as predict
from pack_sim.cli.build_scene import main as build_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE_ITEMS = "sugar_box,apple,bleach_cleanser,pudding_box"
ITEM = "chips_can"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", default="out/heatmaps")
    args = parser.parse_args()
    out = Path(args.out)
    scene_dir = out / "scene"
    if build_scene(["--items", SCENE_ITEMS, "--mode", "order", "--seed", "0", "--out", str(scene_dir)]) != 0:
        raise SystemExit("build_scene failed")
    for name in ("developed", "baseline"):
        result = out / name
        argv = [str(scene_dir / "scene.npz"), "--item", ITEM, "--checkpoint", name, "--yaws", "0,90"]
        if predict(argv + ["--seed", "0", "--out", str(result)]) != 0:
            raise SystemExit(f"predict_affordance failed for {name}")
        figure = ROOT / "docs/figures" / f"heatmap_{ITEM}_{name}.png"
        shutil.copy(result / "heatmap.png", figure)
        best = json.loads((result / "best.json").read_text())
        print(
            json.dumps(
                {"checkpoint": name, "figure": str(figure.relative_to(ROOT)), "best": best.get("best")}
            )
        )


if __name__ == "__main__":
    main()
