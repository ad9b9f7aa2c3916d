"""sim_node: the simulated packing cell on ROS 2 (a thin adapter around PackingSim).

Publishes (latched: reliable + transient local, depth 1, so late subscribers get the last one)
  /pack/scene/cloud     sensor_msgs/PointCloud2 x,y,z,rgb in the box frame, after every change
  /pack/scene/state     std_msgs/String SceneState JSON, same stamp as the cloud it goes with
  /pack/item/cloud      sensor_msgs/PointCloud2 x,y,z,rgb of the presented item, in the item frame
and (reliable, volatile) /pack/sim/place_result: PlacementResult JSON for each command.

Subscribes (reliable)
  /pack/sim/present  ItemRequest JSON: publish that item's complete cloud
  /pack/sim/place    PlacementCommand JSON: drop the item at (x, y, yaw), then publish the outcome
  /pack/sim/reset    empty text (empty box) or ResetRequest JSON (seeded or given scene)

Every request gets an answer and bad ones are logged with the reason; the node keeps serving:
a placement command (malformed JSON, unknown item, a position outside the box) with a
PlacementResult whose ``error`` says why; a reset with the scene state it leads to, or, refused
(malformed, unknown items, items that do not fit in the box), with the unchanged state and its
``error``. A drop that comes to rest outside the box is taken out again (``outside`` says why).
Every scene state carries this process's ``generation``, so a packer notices a restarted sim.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import uuid

from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from pack_msgs_py import (
    BOX_FRAME,
    ITEM_CLOUD_TOPIC,
    ITEM_FRAME,
    PLACE_COMMAND_TOPIC,
    PLACE_RESULT_TOPIC,
    PRESENT_TOPIC,
    RESET_TOPIC,
    SCENE_CLOUD_TOPIC,
    SCENE_STATE_TOPIC,
    ItemRequest,
    PayloadError,
    PlacementCommand,
    PlacementResult,
    ResetRequest,
    cloud_to_msg,
    command_qos,
    from_string_msg,
    latched_qos,
    to_string_msg,
)
from pack_msgs_py.box import box_from_parameters, box_parameter_table
from pack_msgs_py.node_support import (
    Health,
    Param,
    declare_parameters,
    guarded,
    publish_health,
    run_node,
    stamp_seconds,
)
from pack_msgs_py.sensing import ITEM_POINTS, SCENE_POINTS
from pack_sim.assets.catalogue import UnknownItemError
from pack_sim.camera import CameraConfig
from pack_sim.packing_sim import PackingSim, placement_result
from pack_sim.scene_generation import SCENE_MODES

_CAMERA = CameraConfig()  # the simulated camera's defaults, as the parameters' defaults

PARAMETERS = (  # all read at start-up: a later SetParameters is refused, not accepted and ignored
    Param("seed", 0, "Seed of the initial scene and of the cloud sampling.", read_only=True),
    Param(
        "scene_items",
        [],
        "Items of the initial scene, placed by the scene generator; [] = empty box.",
        str,
        read_only=True,
    ),
    Param(
        "scene_mode",
        "semantic",
        f"Scene generator mode for sampled scenes: {', '.join(SCENE_MODES)}.",
        read_only=True,
    ),
    Param(
        "scene_points",
        SCENE_POINTS,
        "Points in each published scene cloud (uniform over the box pixels).",
        read_only=True,
        limits=(1, 10_000_000),
    ),
    Param(
        "item_points",
        ITEM_POINTS,
        "Points in each published item cloud (area-uniform on the surface).",
        read_only=True,
        limits=(1, 10_000_000),
    ),
    Param(
        "camera_z",
        _CAMERA.height_above_floor,
        "Camera height above the box floor (m), looking straight down.",
        read_only=True,
        limits=(0.01, 100.0),
    ),
    Param("image_width", _CAMERA.width, "Image width (px).", read_only=True, limits=(8, 16384)),
    Param("image_height", _CAMERA.height, "Image height (px).", read_only=True, limits=(8, 16384)),
    Param("camera_fx", _CAMERA.fx, "Focal length x (px).", read_only=True, limits=(1.0, 1e6)),
    Param("camera_fy", _CAMERA.fy, "Focal length y (px).", read_only=True, limits=(1.0, 1e6)),
    Param("ycb_root", "", "Folder with YCB meshes; empty = the procedural catalogue.", read_only=True),
    Param(
        "catalogue",
        "",
        "YAML file of your own items from meshes; empty = the built-in catalogue.",
        read_only=True,
    ),
    Param(
        "render_threads",
        0,
        "Threads of the CPU renderer (lavapipe's LP_NUM_THREADS), set before the first render; "
        "0 = its default, one per core.",
        read_only=True,
    ),
    *box_parameter_table(),
)


class SimNode(Node):
    """Owns one PackingSim; every callback runs on the single-threaded executor (SAPIEN is not
    thread-safe), so requests are served one at a time in arrival order."""

    def __init__(self) -> None:
        super().__init__("sim_node")
        self.params = p = declare_parameters(self, PARAMETERS)
        if p["scene_mode"] not in SCENE_MODES:
            raise ValueError(f"scene_mode must be one of {', '.join(SCENE_MODES)}, got {p['scene_mode']!r}")
        if p["render_threads"] > 0:  # Mesa reads it when the renderer's device is created (below)
            os.environ["LP_NUM_THREADS"] = str(p["render_threads"])
        camera = CameraConfig(
            width=p["image_width"],
            height=p["image_height"],
            fx=p["camera_fx"],
            fy=p["camera_fy"],
            height_above_floor=p["camera_z"],
        )
        t = time.perf_counter()
        self.sim = PackingSim(
            camera=camera,
            n_points=p["scene_points"],
            ycb_root=p["ycb_root"] or None,
            box=box_from_parameters(p),
            catalogue=p["catalogue"] or None,
        )
        self.scene_pub = self.create_publisher(PointCloud2, SCENE_CLOUD_TOPIC, latched_qos())
        self.state_pub = self.create_publisher(String, SCENE_STATE_TOPIC, latched_qos())
        self.item_pub = self.create_publisher(PointCloud2, ITEM_CLOUD_TOPIC, latched_qos())
        self.result_pub = self.create_publisher(String, PLACE_RESULT_TOPIC, command_qos())
        self.observations = 0
        self.generation = uuid.uuid4().hex[:12]
        self.health = Health()
        publish_health(self, self.health)
        self._reset(ResetRequest(seed=p["seed"], items=tuple(p["scene_items"]), mode=p["scene_mode"]))
        self.create_subscription(String, PRESENT_TOPIC, self.on_present, command_qos())
        self.create_subscription(String, PLACE_COMMAND_TOPIC, self.on_place, command_qos())
        self.create_subscription(String, RESET_TOPIC, self.on_reset, command_qos())
        self.get_logger().info(
            f"ready in {time.perf_counter() - t:.1f} s: {len(self.sim.world.items)} item(s) in the box, "
            f"scene cloud on {SCENE_CLOUD_TOPIC} ({BOX_FRAME} frame)"
        )

    # --- publishing ----------------------------------------------------------------------------

    def publish_scene(self, request_id: str = "", error: str = "") -> float:
        """Render, publish the scene cloud and the matching state with one stamp; return it (s)."""
        self.observations += 1
        cloud = self.sim.observe(seed=self.params["seed"] + self.observations, instances=False).cloud
        stamp = self.get_clock().now().to_msg()
        self.scene_pub.publish(cloud_to_msg(cloud.xyz, cloud.rgb, frame_id=BOX_FRAME, stamp=stamp))
        state = dataclasses.replace(
            self.sim.scene_state(stamp=stamp_seconds(stamp)),
            generation=self.generation,
            request_id=request_id,
            error=error,
        )
        self.state_pub.publish(to_string_msg(state))
        return stamp_seconds(stamp)

    # --- requests ------------------------------------------------------------------------------

    def _reset(self, request: ResetRequest) -> None:
        items = list(request.items) if request.items is not None else None
        self.sim.reset(seed=request.seed, items=items, mode=request.mode, require_fit=True)  # type: ignore[arg-type]
        self.publish_scene(request.request_id)

    @guarded("reset")
    def on_reset(self, msg: String) -> None:
        request_id = _request_id(msg.data)
        try:
            request = ResetRequest() if not msg.data.strip() else from_string_msg(msg, ResetRequest)
            if request.mode not in SCENE_MODES:
                raise PayloadError(
                    f"reset_request.mode: expected one of {', '.join(SCENE_MODES)}, got {request.mode!r}"
                )
            self._reset(request)
        except (PayloadError, UnknownItemError, ValueError, RuntimeError) as exc:
            self.health.problem(f"reset rejected: {exc}")
            self.get_logger().error(f"reset rejected: {exc}")
            self.publish_scene(request_id, f"reset rejected: {exc}")  # the answer: the unchanged box
            return
        self.get_logger().info(f"reset (seed {request.seed}): {len(self.sim.world.items)} item(s) in the box")

    @guarded("present")
    def on_present(self, msg: String) -> None:
        try:
            request = from_string_msg(msg, ItemRequest)
            cloud = self.sim.item_cloud(request.item, self.params["item_points"], seed=self.params["seed"])
        except (PayloadError, UnknownItemError, ValueError) as exc:
            self.health.problem(f"present rejected: {exc}")
            self.get_logger().error(f"present rejected: {exc}")
            # the answer, as to a refused reset: the box as it is, under the request's id, with the reason
            self.publish_scene(_request_id(msg.data), f"present rejected: {exc}")
            return
        stamp = self.get_clock().now().to_msg()
        self.item_pub.publish(cloud_to_msg(cloud.xyz, cloud.rgb, frame_id=ITEM_FRAME, stamp=stamp))
        self.get_logger().info(f"presented {request.item} ({len(cloud)} points)")

    @guarded("placement")
    def on_place(self, msg: String) -> None:
        try:
            command = from_string_msg(msg, PlacementCommand)
        except PayloadError as exc:
            self.health.problem(f"placement command rejected: {exc}")
            self.get_logger().error(f"placement command rejected: {exc}")
            # Answer even this: its sender waits on the request id, if it sent one.
            unreadable = PlacementCommand(item="?", x=0.0, y=0.0, request_id=_request_id(msg.data))
            self.result_pub.publish(to_string_msg(_error_result(unreadable, f"rejected: {exc}")))
            return
        t = time.perf_counter()
        try:
            outcome = self.sim.place(
                command.item, command.x, command.y, command.yaw, keep_if_unstable=command.keep_if_unstable
            )
        except Exception as exc:  # an unknown item, a position outside the box, or anything else: answer it
            self.health.problem(f"placement of {command.item!r} rejected: {exc}")
            self.get_logger().error(f"placement of {command.item!r} rejected: {exc}")
            self.result_pub.publish(to_string_msg(_error_result(command, str(exc))))
            return
        physics_s = time.perf_counter() - t
        kept = self.sim.keeps(outcome, command.keep_if_unstable)
        if kept:
            self.publish_scene()
        render_s = time.perf_counter() - t - physics_s
        result = dataclasses.replace(
            placement_result(outcome, command.request_id, outside=self.sim.outside_reason(outcome)),
            kept=kept,
            physics_s=physics_s,
            render_s=render_s,
        )
        self.result_pub.publish(to_string_msg(result))
        self.health.count("placements")
        self.get_logger().info(
            f"placed {command.item} at ({command.x:+.3f}, {command.y:+.3f}), "
            f"yaw {math.degrees(command.yaw):.0f} deg: "
            f"{'stable' if outcome.stable else 'UNSTABLE'}, on {outcome.support}"
            f"{'' if kept else ', taken out again'} ({time.perf_counter() - t:.2f} s)"
        )


def _request_id(text: str) -> str:
    """The request_id of a JSON request that may not be valid otherwise ('' if there is none)."""
    try:
        data = json.loads(text)
    except (ValueError, TypeError):
        return ""
    value = data.get("request_id", "") if isinstance(data, dict) else ""
    return value if isinstance(value, str) else ""


def _error_result(command: PlacementCommand, error: str) -> PlacementResult:
    """The answer to a command that could not run: nothing moved, nothing kept."""
    return PlacementResult(
        request_id=command.request_id,
        item=command.item,
        x=command.x,
        y=command.y,
        yaw=command.yaw,
        stable=False,
        at_rest=False,
        inside_box=False,
        start_penetration=False,
        final_position=(command.x, command.y, 0.0),
        final_quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
        drift_xy=0.0,
        rotation_change_deg=0.0,
        support="none",
        error=error,
        kept=False,
    )


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
