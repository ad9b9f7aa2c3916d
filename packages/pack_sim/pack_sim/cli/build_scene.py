"""build_scene: build a packing scene, render it, write the scene cloud (.npz, .ply) and a top-view PNG.

    build_scene --seed 3 --out out/scene
    build_scene --items sugar_box,apple,bleach_cleanser --points 10000 --out out/scene

Prints a JSON summary: items with their class labels and poses, the point count and timings.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pack_msgs_py.cloud_files import CloudFile, save_cloud, save_ply
from pack_sim.assets.catalogue import label_text
from pack_sim.cli.common import add_scene_arguments, camera_config, parse_items, run_cli
from pack_sim.packing_sim import PackingSim
from pack_sim.topview import save_topview_png


def build_and_save(args: argparse.Namespace) -> dict:
    out = Path(args.out)
    t0 = time.perf_counter()
    sim = PackingSim(camera_config(args), args.points, args.ycb_root, catalogue=args.catalogue)
    t_world = time.perf_counter()
    scene = sim.reset(args.seed, parse_items(args.items), args.mode)
    t_scene = time.perf_counter()
    obs = sim.observe(seed=args.seed)
    t_render = time.perf_counter()
    states = sim.item_states()
    cloud = obs.cloud
    meta = {"scene": scene.to_dict(), "items": states, "camera": vars(camera_config(args))}
    save_cloud(
        out / "scene.npz",
        CloudFile(
            cloud.xyz,
            cloud.rgb,
            "box",
            point_fields={"instance": cloud.instance},
            arrays={"box_from_optical": cloud.box_from_optical},
            meta=meta,
        ),
    )
    save_ply(out / "scene.ply", cloud.xyz, cloud.rgb)
    save_topview_png(
        out / "topview.png",
        obs.frame.color,
        cloud.xyz,
        cloud.rgb,
        states,
        sim.world.box,
        title=f"seed {args.seed}, {args.mode} scene",
    )
    t_end = time.perf_counter()
    return {
        "seed": args.seed,
        "mode": args.mode,
        "settled": scene.settled,
        "items": [
            {
                **s,
                "label": label_text(s["hard"], s["stackable"]),
            }
            for s in states
        ],
        "placements": scene.to_dict()["placements"],
        "points": len(cloud),
        "files": {
            k: str(out / f)
            for k, f in (("cloud", "scene.npz"), ("ply", "scene.ply"), ("topview", "topview.png"))
        },
        "timings_s": {
            "world": round(t_world - t0, 3),
            "scene_build_settle": round(t_scene - t_world, 3),
            "render_and_cloud": round(t_render - t_scene, 3),
            "write": round(t_end - t_render, 3),
        },
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="build_scene", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_scene_arguments(parser)
    parser.add_argument("--out", default="out/scene", help="output folder")
    args = parser.parse_args(argv)
    return run_cli(lambda: build_and_save(args))


if __name__ == "__main__":
    raise SystemExit(main())
