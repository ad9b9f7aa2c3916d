"""affordance_node: scores every scene point for placing the presented item (a thin adapter).

Subscribes  scene_cloud (/pack/scene/cloud) and item_cloud (/pack/item/cloud), both remappable.
            With ``*_qos: auto`` each topic gets two subscriptions, reliable + transient local (to
            receive a latched publisher's last cloud on start-up) and best effort + volatile (to
            match a camera driver); a cloud arriving on both is used once.
Publishes   (latched) /pack/affordance/heatmap     PointCloud2 x,y,z,rgb,affordance,yaw
                      /pack/affordance/best_placement  PoseStamped (position + yaw), box frame
                      /pack/affordance/top_k        PoseArray, best first
                      /pack/affordance/prediction   AffordancePrediction JSON (scores, input stamps)
Output stamps are the scene cloud's stamp: the poses describe that scene.

The network runs in a worker thread on the newest (scene, item) pair, so callbacks never block
and a stream of clouds never queues up stale work. A bad cloud is logged with its reason and
skipped; the node keeps serving.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from pack_affordance.checkpoint import resolve_checkpoint
from pack_affordance.inference import AffordancePredictor
from pack_affordance.placement_scoring import (
    PlacementScorer,
    ReceivedCloud,
    ScoredPair,
    ScoringConfig,
)
from pack_msgs_py import (
    BEST_PLACEMENT_TOPIC,
    BOX_FRAME,
    HEATMAP_TOPIC,
    ITEM_CLOUD_TOPIC,
    ITEM_FRAME,
    PREDICTION_TOPIC,
    SCENE_CLOUD_TOPIC,
    TOP_K_TOPIC,
    CloudFormatError,
    cloud_to_msg,
    latched_qos,
    msg_to_cloud,
    pose_array,
    pose_stamped,
    to_string_msg,
)
from pack_msgs_py.node_support import Param, declare_parameters, run_node, stamp_seconds

PARAMETERS = (
    Param("checkpoint", "developed", "Shipped model name (developed, baseline) or a checkpoint path."),
    Param("features", "", "Expected model input, xyzrgb or xyz; empty = whatever the checkpoint uses."),
    Param("scene_points", 10000, "Scene points scored (larger clouds are subsampled, seeded); 0 = all."),
    Param("item_points", 10000, "Item points used (larger clouds are subsampled, seeded); 0 = all."),
    Param("k", 5, "Placements in the top-k PoseArray (distinct by min_distance)."),
    Param("min_distance", 0.03, "Minimum xy distance (m) between top-k placements."),
    Param("yaws_deg", [0.0, 90.0], "Item yaws scored (degrees); each point keeps its best yaw."),
    Param("device", "cpu", "Torch device: cpu or cuda."),
    Param("threads", 0, "Torch CPU threads; 0 = torch's default."),
    Param("scene_frame", BOX_FRAME, "Required frame of scene clouds; empty = accept any."),
    Param("item_frame", ITEM_FRAME, "Required frame of item clouds; empty = accept any."),
    Param(
        "item_must_follow_scene",
        True,
        "Skip pairs whose item cloud is older than the scene (simulator protocol); false for streams.",
    ),
    Param("scene_qos", "auto", "Scene subscription: auto (latched + sensor), latched, sensor, reliable."),
    Param("item_qos", "auto", "Item subscription: auto, latched, sensor or reliable."),
    Param("min_points", 256, "Clouds with fewer finite points are skipped."),
    Param("max_invalid_fraction", 0.5, "Clouds with a larger share of NaN/inf points are skipped."),
    Param("seed", 0, "Seed of the subsampling and the query points (results are reproducible)."),
)

QOS_CHOICES = ("auto", "latched", "sensor", "reliable")


def subscription_profiles(choice: str) -> list[QoSProfile]:
    """The QoS profiles one cloud input subscribes with (see the module docstring)."""
    latched = latched_qos()
    sensor = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=2,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )
    reliable = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
    table = {"auto": [latched, sensor], "latched": [latched], "sensor": [sensor], "reliable": [reliable]}
    if choice not in table:
        raise ValueError(f"cloud QoS must be one of {QOS_CHOICES}, got {choice!r}")
    return table[choice]


class CloudInput:
    """The newest decoded cloud of one input topic, deduplicated across its subscriptions."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.latest: ReceivedCloud | None = None
        self.seq = 0
        self._last_key: Any = None

    def offer(self, msg: PointCloud2, need_rgb: bool) -> bool:
        """Decode and keep the cloud; False if it was already seen. Raises CloudFormatError."""
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id, msg.width, msg.height)
        if key == self._last_key:
            return False
        self._last_key = key
        cloud = msg_to_cloud(msg, require_rgb=need_rgb)
        self.latest = ReceivedCloud(cloud, int(msg.width) * int(msg.height), stamp_seconds(msg.header.stamp))
        self.seq += 1
        return True


class AffordanceNode(Node):
    def __init__(self) -> None:
        super().__init__("affordance_node")
        p = declare_parameters(self, PARAMETERS)
        for key in ("scene_qos", "item_qos"):
            subscription_profiles(p[key])  # fail at start-up on a typo, not silently later
        path = resolve_checkpoint(p["checkpoint"])
        predictor = AffordancePredictor(path, threads=p["threads"] or None, device=p["device"])
        if p["features"] and p["features"] != predictor.features:
            raise ValueError(
                f"parameter features={p['features']!r} but checkpoint {path.name} uses {predictor.features!r}"
            )
        config = ScoringConfig(
            yaws_deg=tuple(float(y) for y in p["yaws_deg"]),
            top_k=p["k"],
            min_distance=p["min_distance"],
            scene_points=p["scene_points"],
            item_points=p["item_points"],
            scene_frame=p["scene_frame"],
            item_frame=p["item_frame"],
            item_must_follow_scene=p["item_must_follow_scene"],
            min_points=p["min_points"],
            max_invalid_fraction=p["max_invalid_fraction"],
            seed=p["seed"],
        )
        self.scorer = PlacementScorer(predictor, config, str(p["checkpoint"]))
        self.inputs = {"scene": CloudInput("scene"), "item": CloudInput("item")}
        self._cond = threading.Condition()
        self._stop = False
        self._done: tuple[int, int] = (0, 0)
        self.predictions = 0

        self.heatmap_pub = self.create_publisher(PointCloud2, HEATMAP_TOPIC, latched_qos())
        self.best_pub = self.create_publisher(PoseStamped, BEST_PLACEMENT_TOPIC, latched_qos())
        self.top_k_pub = self.create_publisher(PoseArray, TOP_K_TOPIC, latched_qos())
        self.prediction_pub = self.create_publisher(String, PREDICTION_TOPIC, latched_qos())
        for what, topic, choice in (
            ("scene", SCENE_CLOUD_TOPIC, p["scene_qos"]),
            ("item", ITEM_CLOUD_TOPIC, p["item_qos"]),
        ):
            for profile in subscription_profiles(choice):
                self.create_subscription(PointCloud2, topic, lambda m, w=what: self.on_cloud(w, m), profile)
        self._worker = threading.Thread(target=self._work, name="affordance_worker", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"ready: {path.name} ({predictor.features}), yaws {list(config.yaws_deg)} deg, "
            f"top {config.top_k}; "
            f"listening on {self.resolve_topic_name(SCENE_CLOUD_TOPIC)} and "
            f"{self.resolve_topic_name(ITEM_CLOUD_TOPIC)}"
        )

    # --- input ---------------------------------------------------------------------------------

    def on_cloud(self, what: str, msg: PointCloud2) -> None:
        try:
            with self._cond:
                fresh = self.inputs[what].offer(msg, self.scorer.need_rgb)
                if fresh:
                    self._cond.notify()
        except CloudFormatError as exc:
            self.get_logger().warning(f"{what} cloud skipped: {exc}")

    def _pending(self) -> tuple[ReceivedCloud, ReceivedCloud, tuple[int, int]] | None:
        scene, item = self.inputs["scene"], self.inputs["item"]
        key = (scene.seq, item.seq)
        if scene.latest is None or item.latest is None or key == self._done:
            return None
        return scene.latest, item.latest, key

    # --- work ----------------------------------------------------------------------------------

    def _work(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stop or self._pending() is not None)
                if self._stop:
                    return
                scene, item, key = self._pending()  # type: ignore[misc]
                self._done = key
            problem = self.scorer.problem(scene, item)
            if problem is not None:
                waiting = problem.endswith("waiting for the next item")
                (self.get_logger().info if waiting else self.get_logger().warning)(f"pair skipped: {problem}")
                continue
            try:
                scored = self.scorer.score(scene, item)
            except Exception as exc:  # keep serving whatever the network made of this input
                self.get_logger().error(f"scoring failed: {type(exc).__name__}: {exc}")
                continue
            self.publish(scored, scene)

    def publish(self, scored: ScoredPair, scene: ReceivedCloud) -> None:
        t = time.perf_counter()
        h, stamp, frame = scored.heatmap, scene.cloud.stamp, scene.cloud.frame_id
        yaw = h.yaws[h.yaw_index].astype(np.float32)
        self.heatmap_pub.publish(
            cloud_to_msg(h.xyz, scored.scene_rgb, {"affordance": h.scores, "yaw": yaw}, frame, stamp)
        )
        best = scored.prediction.candidates[0]
        self.best_pub.publish(
            pose_stamped((best.x, best.y, best.z), yaw=best.yaw, frame_id=frame, stamp=stamp)
        )
        c = scored.prediction.candidates
        self.top_k_pub.publish(
            pose_array([(k.x, k.y, k.z) for k in c], frame, stamp, yaws=[k.yaw for k in c])
        )
        self.prediction_pub.publish(to_string_msg(scored.prediction))
        self.predictions += 1
        self.get_logger().info(
            f"prediction {self.predictions}: {scored.prediction.scene_points} scene x "
            f"{scored.prediction.item_points} item points in {scored.prediction.seconds:.2f} s "
            f"(+{time.perf_counter() - t:.3f} s publish); best ({best.x:+.3f}, {best.y:+.3f}, {best.z:.3f}) "
            f"yaw {np.degrees(best.yaw):.0f} deg, a = {best.score:.2f}"
        )

    def close(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._worker.join(timeout=5.0)


def main(args: list[str] | None = None) -> int:
    return run_node(AffordanceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
