"""record_sim_bag: a RealSense-style recording of a simulated box, for trying the camera path.

    record_sim_bag --items cracker_box,orange --frames 3 --out out/sim_bag
    record_sim_bag --seed 4 --storage mcap --out out/sim_bag_mcap
    record_sim_bag --items chips_can --format realsense --out out/box.bag

Each frame is the simulated camera's capture with sensor-like noise (depth noise ~ z^2, flying
pixels, invalid pixels, colour noise). ``--format ros2`` (default): a ROS 2 bag with
realsense2_camera's PointCloud2 layout in camera_depth_optical_frame on
/camera/camera/depth/color/points (camera_node ``source:=bag``). ``--format realsense``: a
librealsense .bag (Z16 depth + rgb8 colour + intrinsics, as the RealSense Viewer records;
camera_node ``source:=realsense_bag``). The camera's pose in the box frame is printed; it is
camera_node's default.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pack_msgs_py.names import REALSENSE_CLOUD_TOPIC
from pack_perception.bags import write_cloud_bag
from pack_perception.realsense_bag import write_realsense_bag
from pack_perception.sim_recording import SensorNoise, pixel_index_intrinsics, sensor_cloud, sensor_images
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
    stamps = [start_ns + k * 10**8 for k in range(args.frames)]
    if args.format == "realsense":
        images = [(t, *sensor_images(frame, noise, rng)) for t in stamps]
        k = pixel_index_intrinsics(sim.camera.config.intrinsic_matrix())
        path = write_realsense_bag(args.out, images, k, k)
        points = [int((depth > 0).sum()) for _, depth, _ in images]
    else:
        clouds = [(t, *sensor_cloud(frame, noise, rng, organized=args.organized)) for t in stamps]
        path = write_cloud_bag(args.out, args.topic, clouds, storage=args.storage)
        points = [len(c[1]) for c in clouds]
    return {
        "bag": str(path),
        "format": args.format,
        "topic": args.topic if args.format == "ros2" else "/device_0/sensor_0/Depth_0/image/data",
        "frames": args.frames,
        "points_per_frame": points,
        "items": sim.item_states(),
        "box_from_camera": np.round(frame.box_from_optical, 6).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scene_arguments(ap)
    ap.add_argument("--frames", type=int, default=3, help="clouds in the bag (new noise each)")
    ap.add_argument("--topic", default=REALSENSE_CLOUD_TOPIC)
    ap.add_argument("--format", choices=["ros2", "realsense"], default="ros2", help="see above")
    ap.add_argument("--storage", choices=["sqlite3", "mcap"], default="sqlite3", help="ros2 format only")
    ap.add_argument("--depth-noise", type=float, default=SensorNoise().depth_std_at_1m, help="at 1 m (m)")
    ap.add_argument("--organized", action="store_true", help="keep invalid pixels as NaN rows")
    ap.add_argument("--out", required=True, help="bag folder to create (must not exist)")
    args = ap.parse_args(argv)
    return run_cli(lambda: record(args))


if __name__ == "__main__":
    raise SystemExit(main())
