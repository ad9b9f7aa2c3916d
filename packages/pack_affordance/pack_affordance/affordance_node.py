"""affordance_node: scores every scene point for placing the presented item (a thin adapter).

Subscribes  scene_cloud (/pack/scene/cloud) and item_cloud (/pack/item/cloud), both remappable.
            With ``*_qos: auto`` each topic gets two subscriptions, reliable + transient local (to
            receive a latched publisher's last cloud on start-up) and best effort + volatile (to
            match a camera driver); a cloud arriving on both is used once
            (``pack_msgs_py.cloud_input_profiles``).
Publishes   (latched) /pack/affordance/heatmap     PointCloud2 x,y,z,rgb,affordance,yaw
                      /pack/affordance/best_placement  PoseStamped (position + yaw), box frame
                      /pack/affordance/top_k        PoseArray, best first
                      /pack/affordance/prediction   pack_interfaces/AffordancePrediction (scores, stamps)
Output stamps are the scene cloud's stamp: the poses describe that scene.

A managed (lifecycle) node, so an integrator can bring it up and down without restarting the
process (``~/change_state``, ``~/get_state``):

    unconfigured --configure--> inactive   checkpoint loaded, publishers created (silent)
    inactive     --activate---> active     subscriptions created, worker thread scoring
    active       --deactivate-> inactive   subscriptions removed, worker stopped
    inactive     --cleanup----> unconfigured  publishers removed, model released

With ``autostart`` (the default) it configures and activates itself at start-up, so ``ros2 run``
and the launch file bring it up like a plain node; a failure there ends the process with one line
and status 1. With ``autostart: false`` it waits, unconfigured, for lifecycle commands; a failed
configure is logged and leaves it unconfigured.

Parameters read at configure or activate time are read-only: SetParameters refuses them. The
scoring settings (k, min_distance, yaws_deg, point counts, frames, seed, ...) are validated and
applied to the next pair while the node runs.

The network runs in a worker thread on the newest (scene, item) pair, so callbacks never block
and a stream of clouds never queues up stale work. A bad cloud is logged with its reason and
skipped, and any unexpected error in the worker is logged and the worker goes on: the node keeps
serving.
"""

from __future__ import annotations

import math
import re
import sys
import threading
import time
import zlib
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped
from pack_interfaces.msg import AffordancePrediction as AffordancePredictionMsg
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecyclePublisher, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from sensor_msgs.msg import PointCloud2

from pack_affordance.inference.predictor import AffordancePredictor
from pack_affordance.inference.scoring import (
    PlacementScorer,
    ReceivedCloud,
    ScoredPair,
    ScoringConfig,
)
from pack_affordance.network.checkpoint import resolve_checkpoint
from pack_msgs_py import (
    BEST_PLACEMENT_TOPIC,
    HEATMAP_TOPIC,
    ITEM_CLOUD_TOPIC,
    PREDICTION_TOPIC,
    SCENE_CLOUD_TOPIC,
    TOP_K_TOPIC,
    CloudFormatError,
    cloud_input_profiles,
    cloud_to_msg,
    latched_qos,
    msg_to_cloud,
    pose_array,
    pose_stamped,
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
from pack_msgs_py.typed_msgs import to_msg

_SCORING = ScoringConfig()  # the scoring core's defaults (inference.defaults), as the parameters' defaults

PARAMETERS = (
    Param(
        "checkpoint",
        "developed",
        "Shipped model name (developed, baseline) or a checkpoint path.",
        read_only=True,
    ),
    Param(
        "features",
        "",
        "Expected model input, xyzrgb or xyz; empty = whatever the checkpoint uses.",
        read_only=True,
    ),
    Param(
        "scene_points",
        _SCORING.scene_points,
        "Scene points scored (larger clouds are subsampled, seeded); 0 = all.",
    ),
    Param(
        "item_points",
        _SCORING.item_points,
        "Item points used (larger clouds are subsampled, seeded); 0 = all.",
    ),
    Param("k", _SCORING.top_k, "Placements in the top-k PoseArray (distinct by min_distance)."),
    Param("min_distance", _SCORING.min_distance, "Minimum xy distance (m) between top-k placements."),
    Param("yaws_deg", list(_SCORING.yaws_deg), "Item yaws scored (degrees); each point keeps its best yaw."),
    Param("device", "cpu", "Torch device: cpu or cuda.", read_only=True),
    Param("threads", 0, "Torch CPU threads; 0 = torch's default.", read_only=True),
    Param(
        "compile",
        False,
        "Run the kernel head through torch.compile (slow first call; cached in TORCHINDUCTOR_CACHE_DIR).",
        read_only=True,
    ),
    Param("scene_frame", _SCORING.scene_frame, "Required frame of scene clouds; empty = accept any."),
    Param("item_frame", _SCORING.item_frame, "Required frame of item clouds; empty = accept any."),
    Param(
        "item_must_follow_scene",
        _SCORING.item_must_follow_scene,
        "Skip pairs whose item cloud is older than the scene (simulator protocol); false for streams.",
    ),
    Param(
        "scene_qos",
        "auto",
        "Scene subscription: auto (latched + sensor), latched, sensor, reliable.",
        read_only=True,
    ),
    Param("item_qos", "auto", "Item subscription: auto, latched, sensor or reliable.", read_only=True),
    Param("min_points", _SCORING.min_points, "Clouds with fewer finite points are skipped."),
    Param(
        "max_invalid_fraction",
        _SCORING.max_invalid_fraction,
        "Clouds with a larger share of NaN/inf points are skipped.",
    ),
    Param("seed", _SCORING.seed, "Seed of the subsampling and the query points (results are reproducible)."),
    Param(
        "max_outside_fraction",
        _SCORING.max_outside_fraction,
        "Scene clouds with a larger share of points outside the box (box_margin around it) are skipped.",
    ),
    Param(
        "box_margin",
        _SCORING.box_margin,
        "Margin around the box (m) within which scene points count as in it.",
    ),
    Param(
        "keep_inside_walls",
        _SCORING.keep_inside_walls,
        "Score 0 where the item's footprint (its cloud turned by the yaw) would cross the box's inner walls.",
    ),
    Param(
        "wall_margin",
        _SCORING.wall_margin,
        "Clearance (m) the footprint keeps from the inner walls (where keep_inside_walls applies).",
    ),
    Param(
        "box_turns",
        _SCORING.box_turns,
        "2 (4: square box) = scores averaged over the box turned by half (quarter) turns; 1.5-2x the time.",
    ),
    *box_parameter_table(),
    Param(
        "autostart",
        True,
        "Configure and activate at start-up; false = wait unconfigured for lifecycle commands.",
        read_only=True,
    ),
)

READ_ONLY = frozenset(p.name for p in PARAMETERS if p.read_only)
"""Read at configure/activate time only; SetParameters refuses them (set them at start-up)."""

WAITING_SUFFIX = "waiting for the next item"
SKIP_LOG_PERIOD_S = 5.0
"""Seconds between two log lines of one kind of skipped pair (the first is logged at once)."""


class LogThrottle:
    """Whether a message is due: once per ``period_s`` for each kind (the message with its numbers
    left out), so that a new kind of problem is always logged at once. rclpy's own throttle is per
    call site, which would hide a second kind behind the first."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._last: dict[str, float] = {}

    def due(self, message: str) -> bool:
        kind, now = re.sub(r"[-+]?\d[\d.e+-]*", "#", message), time.monotonic()
        if now - self._last.get(kind, -math.inf) < self.period_s:
            return False
        self._last[kind] = now
        return True


"""How placement_scoring ends the one pair refusal that is normal protocol, not a problem."""

WORKER_JOIN_S = 10.0
"""How long deactivation waits for a pair being scored (a stopped worker never publishes)."""


def scoring_config(p: dict[str, Any]) -> ScoringConfig:
    """The scoring settings from parameter values; ValueError names the bad one.

    Shared by configure and the set-parameters check, so a value refused at run time is refused
    at start-up too.
    """
    if p["k"] < 1:
        raise ValueError(f"k must be >= 1, got {p['k']}")
    if not (math.isfinite(p["min_distance"]) and p["min_distance"] >= 0.0):
        raise ValueError(f"min_distance must be a finite distance >= 0 m, got {p['min_distance']}")
    if p["seed"] < 0:
        raise ValueError(f"seed must be >= 0, got {p['seed']}")
    return ScoringConfig(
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
        box=box_from_parameters(p),
        box_margin=p["box_margin"],
        max_outside_fraction=p["max_outside_fraction"],
        keep_inside_walls=p["keep_inside_walls"],
        wall_margin=p["wall_margin"],
        box_turns=p["box_turns"],
    )


def _plain(value: Any) -> Any:
    """A parameter value with arrays as lists (rclpy hands out array.array for double arrays)."""
    return list(value) if isinstance(value, (list, tuple)) or hasattr(value, "typecode") else value


class CloudInput:
    """The newest decoded cloud of one input topic, deduplicated across its subscriptions."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.latest: ReceivedCloud | None = None
        self.seq = 0
        self._last_key: Any = None

    def offer(self, msg: PointCloud2, need_rgb: bool) -> bool:
        """Decode and keep the cloud; False if it was already seen. Raises CloudFormatError.

        "Seen" is by stamp, frame, size and a checksum of the points: the same sample arriving on
        both subscriptions is used once, but two different clouds are both used even when a driver
        leaves their stamps at zero."""
        key = (
            msg.header.stamp.sec,
            msg.header.stamp.nanosec,
            msg.header.frame_id,
            msg.width,
            msg.height,
            zlib.crc32(memoryview(msg.data)),
        )
        if key == self._last_key:
            return False
        self._last_key = key
        cloud = msg_to_cloud(msg, require_rgb=need_rgb)
        self.latest = ReceivedCloud(cloud, int(msg.width) * int(msg.height), stamp_seconds(msg.header.stamp))
        self.seq += 1
        return True


class AffordanceNode(LifecycleNode):
    """The affordance adapter as a managed node (see the module docstring for the states).

    ``kwargs`` go to rclpy's Node (a context or parameter overrides, e.g. in a test process).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("affordance_node", **kwargs)
        declare_parameters(self, PARAMETERS)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.scorer: PlacementScorer | None = None
        self.inputs = {"scene": CloudInput("scene"), "item": CloudInput("item")}
        self._cond = threading.Condition()  # guards inputs, _done and the worker's wake-ups
        self._skip_log = LogThrottle(SKIP_LOG_PERIOD_S)  # the worker's alone
        self._publish_lock = threading.Lock()  # a worker publishes only while not stopped
        self._done: tuple[int, int] = (0, 0)
        self._output_pubs: list[LifecyclePublisher] = []
        self._cloud_subs: list[Subscription] = []
        self._worker: threading.Thread | None = None
        self._worker_stop = threading.Event()
        self._model = ""
        self._failure: Exception | None = None
        self._quiet_failures = False
        self.predictions = 0
        self.health = Health()
        self.health.checks.append(self._worker_check)
        publish_health(self, self.health)
        if self.get_parameter("autostart").value:
            self._autostart()

    def _autostart(self) -> None:
        """Configure and activate now; a failure raises, and run_node prints it as one line."""
        self._quiet_failures = True  # the reason is printed once, by run_node, as [FATAL]
        try:
            for step in (self.trigger_configure, self.trigger_activate):
                self._failure = None
                if step() != TransitionCallbackReturn.SUCCESS:
                    raise self._failure or RuntimeError(f"autostart: {step.__name__} failed")
        finally:
            self._quiet_failures = False

    def _values(self) -> dict[str, Any]:
        """Current parameter values: transitions read them when they run, not at start-up."""
        return {p.name: _plain(self.get_parameter(p.name).value) for p in PARAMETERS}

    def _fail(self, transition: str, exc: Exception) -> TransitionCallbackReturn:
        """Log why a transition failed (one line) and refuse it: the node stays where it was."""
        self._failure = exc
        if not self._quiet_failures:
            self.get_logger().error(f"{transition} failed: {str(exc) or type(exc).__name__}")
        return TransitionCallbackReturn.FAILURE

    # --- lifecycle -----------------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load the checkpoint and create the publishers (silent until activated)."""
        try:
            p = self._values()
            for key in ("scene_qos", "item_qos"):
                cloud_input_profiles(p[key])  # a typo fails here, not at activation
            config = scoring_config(p)
            path = resolve_checkpoint(p["checkpoint"])
            predictor = AffordancePredictor(
                path, threads=p["threads"] or None, device=p["device"], compile=p["compile"]
            )
            if p["features"] and p["features"] != predictor.features:
                raise ValueError(
                    f"parameter features={p['features']!r} but checkpoint {path.name} uses "
                    f"{predictor.features!r}"
                )
            self.scorer = PlacementScorer(predictor, config, str(p["checkpoint"]))
            self.heatmap_pub = self._publisher(PointCloud2, HEATMAP_TOPIC)
            self.best_pub = self._publisher(PoseStamped, BEST_PLACEMENT_TOPIC)
            self.top_k_pub = self._publisher(PoseArray, TOP_K_TOPIC)
            self.prediction_pub = self._publisher(AffordancePredictionMsg, PREDICTION_TOPIC)
        except Exception as exc:  # bad path, features mismatch, bad QoS choice, device, ...
            self._release()
            return self._fail("configure", exc)
        self._model = f"{path.name} ({predictor.features})"
        self.get_logger().info(
            f"configured: {self._model}, yaws {list(config.yaws_deg)} deg, top {config.top_k}"
            + (f", averaged over {config.box_turns} box turns" if config.box_turns > 1 else "")
            + "; inactive"
        )
        return TransitionCallbackReturn.SUCCESS

    def _publisher(self, msg_type: type, topic: str) -> LifecyclePublisher:
        """A latched lifecycle publisher: it drops whatever is published while inactive."""
        pub = self.create_lifecycle_publisher(msg_type, topic, latched_qos())
        self._output_pubs.append(pub)
        return pub

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Enable the publishers, subscribe and start the worker."""
        super().on_activate(state)  # the lifecycle publishers go live first, before any prediction
        try:
            p = self._values()
            for what, topic, choice in (
                ("scene", SCENE_CLOUD_TOPIC, p["scene_qos"]),
                ("item", ITEM_CLOUD_TOPIC, p["item_qos"]),
            ):
                for profile in cloud_input_profiles(choice):
                    self._cloud_subs.append(
                        self.create_subscription(
                            PointCloud2, topic, lambda m, w=what: self.on_cloud(w, m), profile
                        )
                    )
            self._start_worker()
        except Exception as exc:
            self._stop_input()
            super().on_deactivate(state)
            return self._fail("activate", exc)
        self.get_logger().info(
            f"ready: {self._model}; listening on {self.resolve_topic_name(SCENE_CLOUD_TOPIC)} and "
            f"{self.resolve_topic_name(ITEM_CLOUD_TOPIC)}"
        )
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Unsubscribe and stop the worker: an inactive node publishes nothing."""
        self._stop_input()
        super().on_deactivate(state)
        self.get_logger().info("inactive: subscriptions removed, worker stopped")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Remove the publishers and release the model (back to unconfigured)."""
        self._release()
        self.get_logger().info("unconfigured: model released")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything, from whichever state (finalized)."""
        self._release()
        self.get_logger().info("finalized")
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: release everything and go back to unconfigured."""
        self.get_logger().error(f"a transition from {state.label} raised; releasing everything")
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _start_worker(self) -> None:
        """A fresh thread with its own stop event, so a stopped one can never publish again."""
        self._worker_stop = threading.Event()
        self._worker = threading.Thread(
            target=self._work, args=(self._worker_stop,), name="affordance_worker", daemon=True
        )
        self._worker.start()

    def _stop_input(self) -> None:
        """Remove the subscriptions and stop the worker; once this returns, nothing is published."""
        for sub in self._cloud_subs:
            self.destroy_subscription(sub)
        self._cloud_subs.clear()
        worker, self._worker = self._worker, None
        if worker is None:
            return
        with self._publish_lock:  # waits for a publish in progress; later ones see the stop
            self._worker_stop.set()
        with self._cond:
            self._cond.notify_all()
        worker.join(timeout=WORKER_JOIN_S)
        if worker.is_alive():
            self.get_logger().warning(
                f"worker still scoring a pair after {WORKER_JOIN_S:.0f} s; it exits without publishing"
            )

    def _release(self) -> None:
        """Undo configure and activate, whatever of them happened (idempotent)."""
        self._stop_input()
        for pub in self._output_pubs:
            self.destroy_lifecycle_publisher(pub)
        self._output_pubs.clear()
        with self._cond:
            self.scorer = None
            self.inputs = {"scene": CloudInput("scene"), "item": CloudInput("item")}
            self._done = (0, 0)

    def close(self) -> None:
        """At process exit (run_node): stop the worker and release the model."""
        self._release()

    # --- parameters ----------------------------------------------------------------------------

    def _check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a scoring setting that would not work, with the reason (rclpy already refused
        read-only and wrongly typed ones)."""
        values = self._values()
        values.update({p.name: _plain(p.value) for p in params})
        try:
            scoring_config(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Parameter]) -> None:
        """Apply accepted scoring settings from the next pair on (or at configure if unconfigured)."""
        try:
            with self._cond:
                if self.scorer is not None:
                    self.scorer.config = scoring_config(self._values())
            changed = ", ".join(f"{p.name}={_plain(p.value)!r}" for p in params)
            self.get_logger().info(f"parameters set: {changed}")
        except Exception as exc:  # checked in _check_parameters; never let it reach the executor
            self.get_logger().error(f"parameters not applied: {exc}")

    # --- input ---------------------------------------------------------------------------------

    @guarded("cloud input")
    def on_cloud(self, what: str, msg: PointCloud2) -> None:
        """Keep the newest cloud and wake the worker; decoding errors are logged, never raised."""
        try:
            with self._cond:
                if self.scorer is None:
                    return
                fresh = self.inputs[what].offer(msg, self.scorer.need_rgb)
                if fresh:
                    self._cond.notify()
        except CloudFormatError as exc:
            self.health.problem(f"{what} cloud skipped: {exc}")
            self.get_logger().warning(f"{what} cloud skipped: {exc}")

    def _pending(self) -> tuple[ReceivedCloud, ReceivedCloud, tuple[int, int]] | None:
        """The newest pair if it has not been handled yet (call with the condition held)."""
        scene, item = self.inputs["scene"], self.inputs["item"]
        key = (scene.seq, item.seq)
        if scene.latest is None or item.latest is None or key == self._done:
            return None
        return scene.latest, item.latest, key

    # --- work ----------------------------------------------------------------------------------

    def _work(self, stop: threading.Event) -> None:
        """The worker thread: one pair at a time until stopped; an error never ends it."""
        while not stop.is_set():
            try:
                self._work_once(stop)
            except Exception as exc:
                self._worker_error(exc)
                stop.wait(0.1)  # a persistent fault logs ten lines a second, not a flood

    def _worker_check(self) -> str | None:
        """ERROR on /diagnostics if the node is active but its worker thread is gone."""
        worker = self._worker
        if worker is not None and not worker.is_alive() and not self._worker_stop.is_set():
            return "the scoring worker thread stopped"
        return None

    def _worker_error(self, exc: Exception) -> None:
        """Say what went wrong, whatever state the logger is in: the worker must not die silently."""
        message = f"worker: unexpected {type(exc).__name__}: {exc}; pair dropped, still serving"
        self.health.problem(message)
        try:
            self.get_logger().error(message)
        except Exception:  # the logger itself failed (process shutting down): still say it
            print(f"[ERROR] [affordance_node]: {message}", file=sys.stderr, flush=True)

    def _work_once(self, stop: threading.Event) -> None:
        """Wait for a new pair, then check, score and publish it (unless stopped meanwhile)."""
        with self._cond:
            self._cond.wait_for(lambda: stop.is_set() or self._pending() is not None)
            pending = None if stop.is_set() else self._pending()
            if pending is None or self.scorer is None:
                return
            scene, item, key = pending
            self._done = key  # before anything can fail: a bad pair is never retried in a loop
            scorer = self.scorer
        problem = scorer.problem(scene, item)
        if problem is not None:
            # Two call sites: an rclpy logger call site must keep one severity. Each kind of skip
            # logged once per SKIP_LOG_PERIOD_S: a camera at 30 Hz repeats the same one 30 times a
            # second (the health counts every one).
            if problem.endswith(WAITING_SUFFIX):
                if self._skip_log.due(problem):
                    self.get_logger().info(f"pair skipped: {problem}")
            else:
                self.health.problem(f"pair skipped: {problem}")
                if self._skip_log.due(problem):
                    self.get_logger().warning(f"pair skipped: {problem}")
            return
        try:
            scored = scorer.score(scene, item)
        except Exception as exc:  # keep serving whatever the network made of this input
            self.health.problem(f"scoring failed: {type(exc).__name__}: {exc}")
            self.get_logger().error(f"scoring failed: {type(exc).__name__}: {exc}")
            return
        with self._publish_lock:
            if not stop.is_set():  # deactivated while scoring: an inactive node publishes nothing
                self.publish(scored, scene)

    def publish(self, scored: ScoredPair, scene: ReceivedCloud) -> None:
        """The four outputs of one pair, all stamped with the scene cloud's stamp."""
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
        self.prediction_pub.publish(to_msg(scored.prediction))
        self.predictions += 1
        self.health.count("predictions")
        self.get_logger().info(
            f"prediction {self.predictions}: {scored.prediction.scene_points} scene x "
            f"{scored.prediction.item_points} item points in {scored.prediction.seconds:.2f} s "
            f"(+{time.perf_counter() - t:.3f} s publish); best ({best.x:+.3f}, {best.y:+.3f}, {best.z:.3f}) "
            f"yaw {np.degrees(best.yaw):.0f} deg, a = {best.score:.2f}"
        )


def main(args: list[str] | None = None) -> int:
    return run_node(AffordanceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
