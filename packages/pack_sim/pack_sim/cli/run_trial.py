"""run_trial: build a scene and run one placement trial; print its outcome as JSON.

run_trial --seed 3 --item apple --x 0.05 --y -0.1
run_trial --items cracker_box --item sugar_box --x -0.1 --y -0.1 --yaw 1.57
"""

from __future__ import annotations

import argparse

from pack_sim.cli.common import add_scene_arguments, camera_config, parse_items, run_cli
from pack_sim.packing_sim import PackingSim


def trial(args: argparse.Namespace) -> dict:
    sim = PackingSim(camera_config(args), args.points, args.ycb_root, catalogue=args.catalogue)
    sim.library.spec(args.item)  # unknown item: fail before building the scene
    sim.world.box.check_inside(args.x, args.y)
    scene = sim.reset(args.seed, parse_items(args.items), args.mode)
    outcome = sim.trial(args.item, args.x, args.y, args.yaw)
    return {
        "scene": {"seed": args.seed, "items": sim.item_states()},
        "outcome": outcome.to_dict(),
        "scene_settled": scene.settled,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="run_trial", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_scene_arguments(parser)
    parser.add_argument("--item", required=True, help="acting item to drop")
    parser.add_argument("--x", type=float, required=True, help="drop position x in the box frame (m)")
    parser.add_argument("--y", type=float, required=True, help="drop position y in the box frame (m)")
    parser.add_argument("--yaw", type=float, default=0.0, help="yaw about z (rad)")
    args = parser.parse_args(argv)
    return run_cli(lambda: trial(args))


if __name__ == "__main__":
    raise SystemExit(main())
