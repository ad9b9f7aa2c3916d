"""record_sim_bag: a RealSense-style recording of a simulated box, for trying the camera path.

    record_sim_bag --items cracker_box,orange --frames 3 --out out/sim_bag
    record_sim_bag --seed 4 --storage mcap --out out/sim_bag_mcap
    record_sim_bag --items chips_can --format realsense --out out/box.db3
    record_sim_bag --items chips_can --format realsense --out out/box.bag

Each frame is the simulated camera's capture with sensor-like noise (depth noise ~ z^2, flying
pixels, invalid pixels, colour noise). ``--format ros2`` (default): a ROS 2 bag with
realsense2_camera's PointCloud2 layout in camera_depth_optical_frame on
/camera/camera/depth/color/points (camera_node ``source:=bag``). ``--format realsense``: a
RealSense recording of Z16 depth and RGB8 colour with the simulated camera's intrinsics and the
depth units (camera_node ``source:=realsense_bag``): ``--out X.db3`` records through the RealSense
SDK itself (an rs.software_device and rs.recorder: what pyrealsense2 2.59 and today's RealSense
Viewer record), ``--out X.bag`` writes the SDK's ROS 1 layout (what its recorder wrote up to 2.57;
2.59 plays it but records .db3 only). The camera's pose in the box frame is printed; it is
camera_node's default.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pack_msgs_py.names import REALSENSE_CLOUD_TOPIC
from pack_perception.bags import write_cloud_bag
from pack_perception.realsense_bag import Intrinsics, write_realsense_bag
from pack_perception.sim_recording import SensorNoise, pixel_index_intrinsics, sensor_cloud, sensor_images
from pack_sim.cli.common import add_scene_arguments, camera_config, parse_items, run_cli
from pack_sim.packing_sim import PackingSim

REALSENSE_SUFFIXES = {".db3": "RealSense SDK recorder", ".bag": "ROS 1 .bag in the SDK's layout"}


def record(args: argparse.Namespace) -> dict:
    """Simulate the scene once, record ``--frames`` noisy frames of it, return a summary."""
    if Path(args.out).exists():
        raise ValueError(f"{args.out} already exists; a bag is never overwritten")
    suffix = Path(args.out).suffix
    if args.format == "realsense" and suffix not in REALSENSE_SUFFIXES:
        raise ValueError(
            f"--format realsense writes a .db3 (through the RealSense SDK) or a .bag, got {args.out}"
        )
    if args.format == "realsense" and suffix == ".db3":
        from pack_perception.realsense_sdk import sdk_version

        if sdk_version() is None:
            raise ValueError(
                "a .db3 is recorded through the RealSense SDK: pip install pyrealsense2 (or --out X.bag)"
            )
    sim = PackingSim(camera_config(args), args.points, args.ycb_root, catalogue=args.catalogue)
    sim.reset(args.seed, parse_items(args.items), args.mode)
    frame = sim.observe(seed=args.seed).frame
    rng = np.random.default_rng(args.seed)
    noise = SensorNoise(depth_std_at_1m=args.depth_noise)
    start_ns = time.time_ns()
    stamps = [start_ns + k * 10**8 for k in range(args.frames)]
    topic = args.topic
    if args.format == "realsense":
        images = [(t, *sensor_images(frame, noise, rng, args.depth_units)) for t in stamps]
        h, w = frame.valid.shape
        intr = Intrinsics.from_matrix(pixel_index_intrinsics(sim.camera.config.intrinsic_matrix()), w, h)
        if suffix == ".db3":
            from pack_perception.realsense_sdk import write_sdk_recording

            path = write_sdk_recording(args.out, images, intr, intr, args.depth_units)
            topic = "/device_0/sensor_0/Depth_0/image/data/compressedDepth"
        else:
            path = write_realsense_bag(args.out, images, intr, intr, args.depth_units)
            topic = "/device_0/sensor_0/Depth_0/image/data"
        points = [int((depth > 0).sum()) for _, depth, _ in images]
    else:
        clouds = [(t, *sensor_cloud(frame, noise, rng, organized=args.organized)) for t in stamps]
        path = write_cloud_bag(args.out, args.topic, clouds, storage=args.storage)
        points = [len(c[1]) for c in clouds]
    return {
        "bag": str(path),
        "format": args.format,
        "writer": REALSENSE_SUFFIXES[suffix] if args.format == "realsense" else f"rosbag2 {args.storage}",
        "topic": topic,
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
    ap.add_argument("--depth-units", type=float, default=0.001, help="realsense format: m per depth unit")
    ap.add_argument(
        "--out", required=True, help="bag folder, or .db3 / .bag file, to create (must not exist)"
    )
    args = ap.parse_args(argv)
    return run_cli(lambda: record(args))


if __name__ == "__main__":
    raise SystemExit(main())
