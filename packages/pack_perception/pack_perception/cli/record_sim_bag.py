"""record_sim_bag: a RealSense-style ROS 2 bag of a simulated box, for trying the camera path.

    record_sim_bag --items cracker_box,orange --frames 3 --out out/sim_bag
    record_sim_bag --seed 4 --storage mcap --out out/sim_bag_mcap

Each frame is the simulated camera's capture with sensor-like noise (depth noise ~ z^2, flying
pixels, invalid pixels, colour noise), in camera_depth_optical_frame and realsense2_camera's cloud
layout, on /camera/camera/depth/color/points. The camera's pose in the box frame is printed (and
is camera_node's default), so ``camera_node --ros-args -p source:=bag -p bag_path:=...`` replays it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pack_msgs_py.names import REALSENSE_CLOUD_TOPIC
from pack_perception.bags import write_cloud_bag
from pack_perception.sim_recording import SensorNoise, sensor_cloud
from pack_sim.cli.common import add_scene_arguments, camera_config, parse_items, run_cli
from pack_sim.packing_sim import PackingSim


def record(args: argparse.Namespace) -> dict:
    if Path(args.out).exists():
        raise ValueError(f"{args.out} already exists; a bag is never overwritten")
    sim = PackingSim(camera_config(args), args.points, args.ycb_root)
    sim.reset(args.seed, parse_items(args.items), args.mode)
    frame = sim.observe(seed=args.seed).frame
    rng = np.random.default_rng(args.seed)
    noise = SensorNoise(depth_std_at_1m=args.depth_noise)
    start_ns = time.time_ns()
    clouds = [
        (start_ns + k * 10**8, *sensor_cloud(frame, noise, rng, organized=args.organized))
        for k in range(args.frames)
    ]
    path = write_cloud_bag(args.out, args.topic, clouds, storage=args.storage)
    return {
        "bag": str(path),
        "topic": args.topic,
        "frames": args.frames,
        "points_per_frame": [len(c[1]) for c in clouds],
        "items": sim.item_states(),
        "box_from_camera": np.round(frame.box_from_optical, 6).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scene_arguments(ap)
    ap.add_argument("--frames", type=int, default=3, help="clouds in the bag (new noise each)")
    ap.add_argument("--topic", default=REALSENSE_CLOUD_TOPIC)
    ap.add_argument("--storage", choices=["sqlite3", "mcap"], default="sqlite3")
    ap.add_argument("--depth-noise", type=float, default=SensorNoise().depth_std_at_1m, help="at 1 m (m)")
    ap.add_argument("--organized", action="store_true", help="keep invalid pixels as NaN rows")
    ap.add_argument("--out", required=True, help="bag folder to create (must not exist)")
    args = ap.parse_args(argv)
    return run_cli(lambda: record(args))


if __name__ == "__main__":
    raise SystemExit(main())
