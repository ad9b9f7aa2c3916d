"""sim_node: the simulated packing cell on ROS 2 (a thin adapter around PackingSim).

Publishes (latched: reliable + transient local, depth 1, so late subscribers get the last one)
  pack/scene/cloud      sensor_msgs/PointCloud2 x,y,z,rgb in the box frame, after every change
  pack/scene/state      pack_interfaces/SceneState, same stamp as the cloud it goes with
  pack/item/cloud       sensor_msgs/PointCloud2 x,y,z,rgb of the presented item, in the item frame
and (reliable, volatile) pack/sim/place_result: the PlacementResult of every drop, for observers.

Serves (pack_interfaces/srv)
  pack/sim/present  Present: publish that item's complete cloud; answers its stamp
  pack/sim/place    Place: drop the item at (x, y, yaw); answers what the drop did
  pack/sim/reset    Reset: an empty box (the default request), a seeded or a given scene

Every request gets an answer and bad ones are logged with the reason; the node keeps serving:
a refused present (an unknown item, a bad field) with ``accepted`` false and the reason; a
placement command (a bad field, an unknown item, a position outside the box) with a result whose
``error`` says why; a reset with the scene state it leads to, or, refused (a bad field, unknown
items, items that do not fit in the box), with the unchanged state and its ``error``. A drop that
comes to rest outside the box is taken out again (``outside`` says why). Every scene state carries
this process's ``generation``, so a packer notices a restarted sim.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
import uuid

from pack_interfaces import msg as im
from pack_interfaces.srv import Place, Present, Reset
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from pack_msgs_py import (
    BOX_FRAME,
    ITEM_CLOUD_TOPIC,
    ITEM_FRAME,
    PLACE_RESULT_TOPIC,
    PLACE_SERVICE,
    PRESENT_SERVICE,
    RESET_SERVICE,
    SCENE_CLOUD_TOPIC,
    SCENE_STATE_TOPIC,
    ItemRequest,
    PayloadError,
    PlacementCommand,
    PlacementResult,
    ResetRequest,
    SceneState,
    cloud_to_msg,
    command_qos,
    latched_qos,
)
from pack_msgs_py.box import box_from_parameters, box_parameter_table
from pack_msgs_py.node_support import (
    Health,
    Param,
    declare_parameters,
    guarded_service,
    publish_health,
    run_node,
    stamp_seconds,
)
from pack_msgs_py.sensing import ITEM_POINTS, SCENE_POINTS
from pack_msgs_py.typed_msgs import from_msg, to_msg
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
        self.state_pub = self.create_publisher(im.SceneState, SCENE_STATE_TOPIC, latched_qos())
        self.item_pub = self.create_publisher(PointCloud2, ITEM_CLOUD_TOPIC, latched_qos())
        self.result_pub = self.create_publisher(im.PlacementResult, PLACE_RESULT_TOPIC, command_qos())
        self.observations = 0
        self.generation = uuid.uuid4().hex[:12]
        self.health = Health()
        publish_health(self, self.health)
        self._reset(ResetRequest(seed=p["seed"], items=tuple(p["scene_items"]), mode=p["scene_mode"]))
        # keep all: a burst of requests queues while one is served (rclpy's default service QoS,
        # keep last 10, dropped all but the last 10 of a burst, never answered)
        self.create_service(Present, PRESENT_SERVICE, self.on_present, qos_profile=command_qos())
        self.create_service(Place, PLACE_SERVICE, self.on_place, qos_profile=command_qos())
        self.create_service(Reset, RESET_SERVICE, self.on_reset, qos_profile=command_qos())
        self.get_logger().info(
            f"ready in {time.perf_counter() - t:.1f} s: {len(self.sim.world.items)} item(s) in the box, "
            f"scene cloud on {SCENE_CLOUD_TOPIC} ({BOX_FRAME} frame)"
        )

    # --- publishing ----------------------------------------------------------------------------

    def publish_scene(self, request_id: str = "", error: str = "") -> SceneState:
        """Render, publish the scene cloud and the matching state with one stamp; return the state."""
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
        self.state_pub.publish(to_msg(state))
        return state

    # --- requests ------------------------------------------------------------------------------

    def _reset(self, request: ResetRequest) -> SceneState:
        items = list(request.items) if request.items is not None else None
        self.sim.reset(seed=request.seed, items=items, mode=request.mode, require_fit=True)  # type: ignore[arg-type]
        return self.publish_scene(request.request_id)

    def _refused(self, what: str, exc: object) -> str:
        message = f"{what} rejected: {exc}"
        self.health.problem(message)
        self.get_logger().error(message)
        return message

    def _reset_refused(
        self, request: Reset.Request, response: Reset.Response, message: str
    ) -> Reset.Response:
        """The answer to a refused reset: the box as it is, under the request's id, with the reason."""
        response.state = to_msg(self.publish_scene(request.request_id, message))
        return response

    @guarded_service(
        "reset", lambda node, request, response, message: node._reset_refused(request, response, message)
    )
    def on_reset(self, request: Reset.Request, response: Reset.Response) -> Reset.Response:
        try:
            reset = from_msg(request, ResetRequest)
            if reset.mode not in SCENE_MODES:
                raise PayloadError(
                    f"reset_request.mode: expected one of {', '.join(SCENE_MODES)}, got {reset.mode!r}"
                )
            response.state = to_msg(self._reset(reset))
        except (PayloadError, UnknownItemError, ValueError, RuntimeError) as exc:
            return self._reset_refused(request, response, self._refused("reset", exc))
        self.get_logger().info(f"reset (seed {reset.seed}): {len(self.sim.world.items)} item(s) in the box")
        return response

    @guarded_service("present", lambda node, request, response, message: _present_refused(response, message))
    def on_present(self, request: Present.Request, response: Present.Response) -> Present.Response:
        try:
            present = from_msg(request, ItemRequest)
            cloud = self.sim.item_cloud(present.item, self.params["item_points"], seed=self.params["seed"])
        except (PayloadError, UnknownItemError, ValueError) as exc:
            return _present_refused(response, self._refused("present", exc))
        stamp = self.get_clock().now().to_msg()
        self.item_pub.publish(cloud_to_msg(cloud.xyz, cloud.rgb, frame_id=ITEM_FRAME, stamp=stamp))
        response.accepted = True
        response.item_stamp = stamp
        response.item_points = len(cloud)
        self.get_logger().info(f"presented {present.item} ({len(cloud)} points)")
        return response

    def _answer_place(self, response: Place.Response, result: PlacementResult) -> Place.Response:
        """The drop's result: the caller's answer, and on the result topic for observers."""
        response.result = to_msg(result)
        self.result_pub.publish(response.result)
        return response

    @guarded_service(
        "placement",
        lambda node, request, response, message: node._answer_place(
            response, _error_result(_command_of(request), message)
        ),
    )
    def on_place(self, request: Place.Request, response: Place.Response) -> Place.Response:
        try:
            command = from_msg(request, PlacementCommand)
        except PayloadError as exc:
            message = self._refused("placement command", exc)
            return self._answer_place(response, _error_result(_command_of(request), message))
        t = time.perf_counter()
        try:
            outcome = self.sim.place(
                command.item, command.x, command.y, command.yaw, keep_if_unstable=command.keep_if_unstable
            )
        except Exception as exc:  # an unknown item, a position outside the box, or anything else: answer it
            message = self._refused(f"placement of {command.item!r}", exc)
            return self._answer_place(response, _error_result(command, message))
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
        self.health.count("placements")
        self.get_logger().info(
            f"placed {command.item} at ({command.x:+.3f}, {command.y:+.3f}), "
            f"yaw {math.degrees(command.yaw):.0f} deg: "
            f"{'stable' if outcome.stable else 'UNSTABLE'}, on {outcome.support}"
            f"{'' if kept else ', taken out again'} ({time.perf_counter() - t:.2f} s)"
        )
        return self._answer_place(response, result)


def _present_refused(response: Present.Response, message: str) -> Present.Response:
    response.accepted = False
    response.error = message
    return response


def _finite(value: float) -> float:
    return value if math.isfinite(value) else 0.0


def _command_of(request: Place.Request) -> PlacementCommand:
    """A command that could not be read, as far as it can be (its answer names it)."""
    return PlacementCommand(
        item=request.item or "?",
        x=_finite(request.x),
        y=_finite(request.y),
        yaw=_finite(request.yaw),
        request_id=request.request_id,
    )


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
