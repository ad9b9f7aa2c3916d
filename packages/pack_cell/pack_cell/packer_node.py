"""packer_node: packs an order through the cell (thesis algorithm 1 over DDS).

For each item: present it (the sim's pack/sim/present service), wait for a prediction on the
current scene and this item (pack/affordance/prediction), drop it at the best candidate (the
pack/sim/place service), retry at the next candidate if it was unstable, judge it (MS/MD, the
plausibility rule) and publish a PackedItem (pack/packer/item_result). After the order: an
OrderResult (pack/packer/result, latched) and a report folder (report.md, results.json, PNGs).

Orders come from the ``order`` parameter (packed once at start-up) or as goals of the
pack/packer/pack_order action (pack_interfaces/action/PackOrder): one feedback per item as it
lands, the OrderResult as the goal's result. Goals sent while an order is packed are queued and
packed in turn. A cancel stops the order before its next item: the items packed stay in the box,
the journal and the report, and the result says ``cancelled``. Every wait has a timeout and names
the node it waits for; a missing prediction is asked for again (the affordance node may be
restarting), and an item that still fails is reported, not hung on. The order runs in a worker
thread; callbacks only store messages and wake it. The placement itself is
``pack_cell.placement_loop`` (thesis algorithm 1), the code the evaluation and the tests run
in-process: this node is its CellClient over the cell's topics and services.

Every goal is answered: a bad one (a wrong field, an unknown item) at once with the reason in its
result (and on pack/packer/result). A set parameter applies from the next order on, or is refused
(``STARTUP_ONLY``, and the read-only ones).

An order cut short (a killed packer, an error) resumes when it is sent again with its order_id:
with the items whose indexes its journal does not hold (``order_journal``), and only into the box
the journal describes. The packer refuses to resume, with the reason, when it has reset or packed
the box for another order since, or when the scene cloud does not show that box: a twin built from
the cloud, the journal's record and the catalogue (never the simulator's state) finds a recorded
item missing or something the record does not explain (``order_journal.box_problem``).
"""

from __future__ import annotations

import queue
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import rclpy
from pack_interfaces import msg as im
from pack_interfaces.action import PackOrder
from pack_interfaces.srv import Place, Present, Reset
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from pack_affordance.inference.heatmap import Heatmap
from pack_cell.box_record import BoxRecord
from pack_cell.cell_view import VIEW_FILE, CellView, free_path
from pack_cell.markers import box_view
from pack_cell.order_journal import (
    JournalError,
    JournalState,
    OrderJournal,
    box_problem,
    clip,
    record_json,
    recovered_item,
)
from pack_cell.order_report import ReportFolder, describe_item
from pack_cell.placement_loop import (
    RETRIES,
    PlacementFailed,
    Prediction,
    box_full,
    failed_item,
    pack_order,
    place_item,
)
from pack_cell.twin import BoxTwin
from pack_cell.verification import (
    VERIFY_BUDGET_S,
    VERIFY_FALLBACK_BUDGET_S,
    VERIFY_FALLBACK_K,
    VERIFY_K,
    VERIFY_MIN_DISTANCE,
    VERIFY_RANK,
    TwinVerifier,
    VerifyConfig,
)
from pack_msgs_py import (
    HEATMAP_TOPIC,
    MARKERS_TOPIC,
    PACK_ITEM_RESULT_TOPIC,
    PACK_ORDER_ACTION,
    PACK_RESULT_TOPIC,
    PLACE_SERVICE,
    PREDICTION_TOPIC,
    PRESENT_SERVICE,
    RESET_SERVICE,
    SCENE_CLOUD_TOPIC,
    SCENE_STATE_TOPIC,
    AffordancePrediction,
    CloudFormatError,
    ItemRequest,
    Order,
    OrderResult,
    PackedItem,
    PayloadError,
    PlacementCommand,
    PlacementResult,
    ResetRequest,
    SceneState,
    command_qos,
    latched_qos,
    msg_to_cloud,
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
from pack_msgs_py.typed_msgs import from_msg, time_to_seconds, to_msg
from pack_sim.assets.catalogue import ItemSpec
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.geometry import does_not_fit
from pack_sim.plausibility import SceneItem

T = TypeVar("T")
STAMP_TOLERANCE_S = 1e-6
RETRIES_LIMIT = 100

PARAMETERS = (
    Param(
        "order",
        [],
        "Items to pack once at start-up (catalogue names); [] = wait for orders on the topic.",
        str,
    ),
    Param("order_id", "", "Name of the start-up order (report folder); empty = a timestamped name."),
    Param("reset_before_order", True, "Reset the simulated box before each order."),
    Param("reset_seed", 0, "Seed of the reset scene."),
    Param("reset_items", [], "Items placed by the reset (scene generator); [] = an empty box.", str),
    Param("report_dir", "pack_reports", "Folder for the order reports (one subfolder per order)."),
    Param(
        "retries",
        RETRIES,
        "Further top-k candidates tried after an unstable drop (0 = keep the first).",
        limits=(0, RETRIES_LIMIT),
    ),
    Param(
        "prediction_attempts",
        3,
        "Times an item is presented before it is reported as failed.",
        limits=(1, 1000),
    ),
    Param(
        "sim_ready_timeout_s", 120.0, "Wait for the simulator's first scene state (s).", limits=(0.1, 86400)
    ),
    Param(
        "prediction_timeout_s",
        20.0,
        "Wait for a prediction after presenting an item (s).",
        limits=(0.1, 86400),
    ),
    Param(
        "present_timeout_s",
        120.0,
        "Wait for the simulator to present an item (s; a mesh item's first presentation prepares it).",
        limits=(0.1, 86400),
    ),
    Param("place_timeout_s", 60.0, "Wait for a placement result (s).", limits=(0.1, 86400)),
    Param(
        "state_timeout_s",
        20.0,
        "Wait for the scene state after a reset or a placement (s).",
        limits=(0.1, 86400),
    ),
    Param("heatmap_png", True, "Save the heatmap of every step as a PNG in the report."),
    Param(
        "view_recording",
        False,
        f"Write each order as a Rerun recording in its report folder ({VIEW_FILE}; pack_cell.cell_view).",
    ),
    Param(
        "view_url",
        "",
        "Stream each order to a running Rerun viewer at this gRPC address (pack_cell --view sets it);"
        " empty = none.",
    ),
    Param(
        "verify",
        True,
        "Check the best candidates in a physics twin of the box before each drop (false: algorithm 1);"
        " an order's goal may say otherwise.",
        read_only=True,
    ),
    Param(
        "verify_k",
        VERIFY_K,
        "Candidates the twin may check per item (best first).",
        read_only=True,
        limits=(1, 100),
    ),
    Param(
        "verify_min_distance",
        VERIFY_MIN_DISTANCE,
        "Distance (m, xy) between two candidates the twin checks (from the heatmap's best places).",
        read_only=True,
        limits=(0.0, 1.0),
    ),
    Param(
        "verify_budget_s",
        VERIFY_BUDGET_S,
        "Seconds of twin checks per item; then the best checked so far is taken.",
        read_only=True,
        limits=(0.01, 3600.0),
    ),
    Param(
        "verify_rank",
        VERIFY_RANK,
        "Order of the twin's checks: packing (the rule's packing preference over the network's and the"
        " twin's own places) or network (the network's best first).",
        read_only=True,
    ),
    Param(
        "verify_fallback_k",
        VERIFY_FALLBACK_K,
        "Of the twin's own places, how many it may check more when the first verify_k passed none (0: none).",
        read_only=True,
        limits=(0, 200),
    ),
    Param(
        "verify_fallback_budget_s",
        VERIFY_FALLBACK_BUDGET_S,
        "Seconds of those checks per item.",
        read_only=True,
        limits=(0.01, 3600.0),
    ),
    Param("exit_when_done", False, "Shut the node down after the start-up order (for scripted runs)."),
    Param("ycb_root", "", "Folder with YCB meshes (must match the simulator's); empty = procedural."),
    Param("catalogue", "", "YAML file of your own items (must match the simulator's); empty = built-in."),
    *box_parameter_table(),
)


STARTUP_ONLY = ("order", "order_id", "exit_when_done", "ycb_root", "catalogue")
"""Parameters read once at start-up (the start-up order, the catalogue): a set is refused, so none is
accepted and then ignored. Every other parameter that is not read-only applies from the next order
on (an order runs with the settings it started with, so its report describes one setup)."""
LOG_CHARS = 200
"""A log line or an answer quotes at most this much of what a sender sent (an order id, an item name,
a rejection naming them): a 1 MB item name is not echoed into a 1 MB log line."""


SERVICE_WAIT_S = 10.0
"""How long a request waits for the simulator's service to appear before the item fails."""
CANCELLED = "cancelled by its sender"


@dataclass
class OrderJob:
    """An order queued or being packed, and who waits for its answer: a PackOrder goal, or nobody
    (the start-up order)."""

    order: Order
    goal: ServerGoalHandle | None = None
    answer: Future = field(default_factory=Future)

    def cancel_requested(self) -> bool:
        return self.goal is not None and self.goal.is_cancel_requested


class WaitTimeout(RuntimeError):
    """A wait ran past its deadline; the message says what was awaited."""


class OrderRefused(RuntimeError):
    """An order that cannot run (a used id, a reset that was refused); the message says why."""


def order_id_problem(order_id: str) -> str | None:
    """Why an order id cannot name a report folder, or None: a plain name, no path."""
    if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}", order_id) or order_id.strip(".") == "":
        return (
            f"order_id {clip(order_id, 60)!r} must be a plain name: letters, digits, _ . - "
            "(no path, at most 100)"
        )
    return None


class PackerNode(Node):
    def __init__(self) -> None:
        super().__init__("packer_node")
        self.p = p = declare_parameters(self, PARAMETERS)
        self.library = ItemLibrary.from_files(p["catalogue"] or None, p["ycb_root"] or None)
        self.box = box_from_parameters(p)
        self.cfg = dict(p)  # the settings of the order being packed (parameters set since: the next)
        # the cell's record of the box (what its resets put in and what it released since): the
        # twin's, and the journal's header; complete once the packer has reset the box itself
        self.record = BoxRecord()
        self._record_complete = False
        self._box_order: str | None = None  # the order whose box the cell holds, as far as it knows
        # the twin: used for the orders whose settings say verify (the parameter, or the goal's)
        self.twin_verifier = TwinVerifier(
            self.library,
            self.box,
            VerifyConfig(
                p["verify_k"],
                p["verify_budget_s"],
                p["verify_min_distance"],
                p["verify_fallback_k"],
                p["verify_fallback_budget_s"],
                p["verify_rank"],
            ),
            record=self.record,
        )
        self._cond = threading.Condition()
        self.state: SceneState | None = None
        self.prediction: AffordancePrediction | None = None
        self.heatmaps: dict[float, PointCloud2] = {}
        self.scene_cloud: PointCloud2 | None = None
        self.orders: queue.Queue[OrderJob | None] = queue.Queue()
        self._job: OrderJob | None = None  # the order being packed
        self._stopping = False
        self.done = threading.Event()  # set when exit_when_done has finished the orders (run_node stops)
        self._scene_stamp = 0.0  # the scene state the current item is placed into
        self._step_heatmap: PointCloud2 | None = None
        self._view: CellView | None = None  # the order's 3D recording (view_recording, view_url)
        self._viewed: tuple[Any, Any] = (None, None)  # the heatmap and prediction a step logged
        # the order being packed (id, report folder, items so far), for the result of an abort
        self._packing: tuple[str, Path, list[PackedItem]] | None = None
        self._before_drop: Callable[[PlacementCommand], None] | None = None  # journals the intent

        self.present_client = self.create_client(Present, PRESENT_SERVICE)
        self.place_client = self.create_client(Place, PLACE_SERVICE)
        self.reset_client = self.create_client(Reset, RESET_SERVICE)
        self.item_result_pub = self.create_publisher(im.PackedItem, PACK_ITEM_RESULT_TOPIC, command_qos())
        self.order_result_pub = self.create_publisher(im.OrderResult, PACK_RESULT_TOPIC, latched_qos())
        self.markers_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, latched_qos())
        self._publish_markers()  # the box, for a viewer that opens before the first order
        self.create_subscription(im.SceneState, SCENE_STATE_TOPIC, self.on_state, latched_qos())
        self.create_subscription(im.AffordancePrediction, PREDICTION_TOPIC, self.on_prediction, latched_qos())
        self.create_subscription(PointCloud2, HEATMAP_TOPIC, self.on_heatmap, latched_qos())
        self.create_subscription(PointCloud2, SCENE_CLOUD_TOPIC, self.on_scene_cloud, latched_qos())
        self.order_server = ActionServer(
            self,
            PackOrder,
            PACK_ORDER_ACTION,
            execute_callback=self._execute,
            goal_callback=lambda goal: GoalResponse.ACCEPT,  # a bad one too: its result says why
            cancel_callback=self._on_cancel,
            # keep all: a burst of goals queues (rclpy's default, keep last 10, drops the rest unanswered)
            goal_service_qos_profile=command_qos(),
            result_service_qos_profile=command_qos(),
            cancel_service_qos_profile=command_qos(),
        )
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        if p["order"]:
            self.orders.put(OrderJob(self._validated(Order(items=tuple(p["order"]), order_id=p["order_id"]))))
            if p["exit_when_done"]:
                self.orders.put(None)
        self.health = Health()
        self.health.checks.append(
            lambda: None if self._worker.is_alive() or self._stopping else "the order worker thread stopped"
        )
        publish_health(self, self.health)
        self._worker = threading.Thread(target=self._work, name="packer_worker", daemon=True)
        self._worker.start()
        start = (
            f"packing {', '.join(p['order'])}" if p["order"] else f"waiting for orders ({PACK_ORDER_ACTION})"
        )
        self.get_logger().info(f"ready: {start}")

    def _validated(self, order: Order) -> Order:
        """The order if the catalogue has every item and each fits the empty box; else ValueError
        naming the first that does not (or an option out of range)."""
        if order.retries is not None and not 0 <= order.retries <= RETRIES_LIMIT:
            raise ValueError(f"order.retries: expected 0 to {RETRIES_LIMIT}, got {order.retries}")
        for k, name in enumerate(order.items):
            try:
                spec = self.library.spec(name)
            except KeyError as exc:  # UnknownItemError
                raise ValueError(
                    f"order.items[{k}]: unknown item {clip(name, 60)!r} (not in the catalogue)"
                ) from exc
            except ValueError as exc:  # a bad variant, a mesh too small
                raise ValueError(f"order.items[{k}]: item {clip(name, 60)!r}: {clip(str(exc), 200)}") from exc
            if problem := does_not_fit(self.box, spec.size):
                raise ValueError(f"order.items[{k}]: {name!r} cannot go into this box: {problem}")
        return order

    # --- parameters: applied from the next order, or refused ---------------------------------

    def _check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse what would be accepted and never applied (read at start-up), and a report_dir
        that cannot be one (rclpy already refused read-only, mistyped and out-of-range values)."""
        for param in params:
            if param.name in STARTUP_ONLY:
                return SetParametersResult(
                    successful=False,
                    reason=f"{param.name} is read at start-up only: restart the packer to change it",
                )
            if param.name == "report_dir":
                folder = Path(str(param.value))
                if not str(param.value).strip() or (folder.exists() and not folder.is_dir()):
                    return SetParametersResult(
                        successful=False, reason=f"report_dir {clip(str(param.value), 100)!r} is not a folder"
                    )
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Parameter]) -> None:
        """Apply accepted settings from the next order on (the order being packed keeps its own)."""
        with self._cond:
            for param in params:
                value = param.value
                self.p[param.name] = list(value) if isinstance(value, (list, tuple)) else value
        changed = ", ".join(f"{q.name}={clip(repr(self.p[q.name]), 100)}" for q in params)
        self.get_logger().info(f"parameters set: {changed} (from the next order)")

    # --- callbacks: store and wake the worker ---------------------------------------------------

    def _store(self, setter: Callable[[], None]) -> None:
        with self._cond:
            setter()
            self._cond.notify_all()

    def _payload(self, msg: Any, cls: type[T], what: str) -> T | None:
        try:
            return from_msg(msg, cls)  # type: ignore[type-var, return-value]
        except PayloadError as exc:
            self.get_logger().warning(f"{what} ignored: {exc}")
            return None

    @guarded("scene state")
    def on_state(self, msg: im.SceneState) -> None:
        state = self._payload(msg, SceneState, "scene state")
        if state is not None:
            self._store(lambda: setattr(self, "state", state))

    @guarded("prediction")
    def on_prediction(self, msg: im.AffordancePrediction) -> None:
        prediction = self._payload(msg, AffordancePrediction, "prediction")
        if prediction is not None:
            self._store(lambda: setattr(self, "prediction", prediction))

    @guarded("heatmap")
    def on_heatmap(self, msg: PointCloud2) -> None:
        def keep() -> None:
            self.heatmaps[stamp_seconds(msg.header.stamp)] = msg
            while len(self.heatmaps) > 4:
                self.heatmaps.pop(next(iter(self.heatmaps)))

        self._store(keep)

    @guarded("scene cloud")
    def on_scene_cloud(self, msg: PointCloud2) -> None:
        self._store(lambda: setattr(self, "scene_cloud", msg))

    # --- the PackOrder action: goals queue for the worker ---------------------------------------

    def _on_cancel(self, goal: ServerGoalHandle) -> CancelResponse:
        self.get_logger().info("cancel requested: the order stops before its next item")
        return CancelResponse.ACCEPT

    async def _execute(self, goal: ServerGoalHandle) -> PackOrder.Result:
        """Queue the goal's order for the worker and await its answer without holding the executor
        (goals sent meanwhile queue behind it); a bad goal is answered at once with the reason."""
        request = goal.request
        try:
            try:
                order = self._validated(from_msg(request, Order))
            except (PayloadError, ValueError) as exc:
                reason = f"order rejected: {clip(str(exc), LOG_CHARS)}"
                result = self._refuse(clip(request.order_id, 100), reason, what="rejected")
            else:
                job = OrderJob(order, goal)
                self.orders.put(job)
                self.get_logger().info(clip(f"order queued: {', '.join(order.items)}", LOG_CHARS))
                result = await job.answer
        except Exception as exc:  # answer whatever went wrong
            result = self._refuse(clip(request.order_id, 100), f"{type(exc).__name__}: {exc}", what="failed")
        if result.cancelled:
            goal.canceled()
        elif result.completed:
            goal.succeed()
        else:
            goal.abort()
        return PackOrder.Result(result=to_msg(result))

    def _cancelled_before(self, order: Order) -> OrderResult:
        """The answer to an order cancelled before it began: nothing packed, the box untouched."""
        self.get_logger().info(clip(f"order {order.order_id!r} cancelled before it began", LOG_CHARS))
        result = OrderResult(
            order_id=order.order_id, items=(), completed=False, report_dir="", seconds=0.0,
            error=f"{CANCELLED} before it began", cancelled=True,
        )  # fmt: skip
        self.order_result_pub.publish(to_msg(result))
        return result

    def _answer(self, job: OrderJob, result: OrderResult) -> None:
        """Hand the worker's result to the goal awaiting it (and wake the executor that runs it)."""
        job.answer.set_result(result)
        executor = self.executor
        if executor is not None:
            executor.wake()

    def _feedback(self, item: PackedItem, done: int, total: int) -> None:
        job = self._job
        if job is not None and job.goal is not None:
            job.goal.publish_feedback(PackOrder.Feedback(item=to_msg(item), done=done, total=total))

    def _cancelled(self) -> str:
        """Why the order stops here, if its sender cancelled it ("" = go on)."""
        job = self._job
        return CANCELLED if job is not None and job.cancel_requested() else ""

    def _verifier(self) -> TwinVerifier | None:
        """The twin if this order verifies (the parameter, or its goal's), else None."""
        return self.twin_verifier if self.cfg["verify"] else None

    # --- waiting ---------------------------------------------------------------------------------

    def _wait(self, ready: Callable[[], T | None], timeout_s: float, what: str) -> T:
        """Block the worker until ``ready()`` returns something, or raise WaitTimeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                if self._stopping or not rclpy.ok(context=self.context):
                    raise WaitTimeout(f"shutting down while waiting for {what}")
                value = ready()
                if value is not None:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise WaitTimeout(f"no {what} within {timeout_s:.0f} s")
                self._cond.wait(timeout=min(left, 0.5))

    def _call(self, client: Any, request: Any, timeout_s: float, node: str, what: str) -> Any:
        """Call one of the simulator's services and wait for its answer, or raise WaitTimeout naming
        the node; a simulator that restarts meanwhile (a new generation) never answers: say so at
        once instead of waiting out the timeout."""
        self._wait(
            lambda: True if client.service_is_ready() else None,
            SERVICE_WAIT_S,
            f"{client.srv_name} service (is {node} running?)",
        )
        generation = self.state.generation if self.state is not None else ""
        future = client.call_async(request)
        future.add_done_callback(lambda _: self._store(lambda: None))

        def answered() -> Any:
            if future.done():
                return future.result()
            if why := self._sim_restarted(generation):
                raise WaitTimeout(f"no answer from {node} to {what}: {why}")
            return None

        try:
            return self._wait(answered, timeout_s, f"answer from {node} to {what}")
        finally:
            if not future.done():
                client.remove_pending_request(future)

    def _now(self) -> float:
        return stamp_seconds(self.get_clock().now().to_msg())

    def _state_after(self, t: float, timeout_s: float, what: str) -> SceneState:
        return self._wait(
            lambda: self.state if self.state and self.state.stamp >= t else None, timeout_s, what
        )

    # --- the order ---------------------------------------------------------------------------------

    def _work(self) -> None:
        count = 0
        while not self._stopping:
            job = self.orders.get()
            if job is None:
                break
            count += 1
            order = job.order
            self._packing, self._job = None, job
            with self._cond:
                self.cfg = dict(self.p)  # this order's settings: the parameters, then its goal's
            if order.retries is not None:
                self.cfg["retries"] = order.retries
            if order.verify is not None:
                self.cfg["verify"] = order.verify
            if job.cancel_requested():  # cancelled while it waited its turn: nothing was done
                self._job = None
                self._answer(job, self._cancelled_before(order))
                continue
            try:
                result = self.pack(order, count)
            except OrderRefused as exc:
                result = self._refuse(order.order_id, str(exc))
            except WaitTimeout as exc:
                if self._stopping:
                    self._answer(
                        job, self._refuse(order.order_id, "the packer is shutting down", what="stopped")
                    )
                    return
                result = self._abort(order, str(exc))
            except Exception as exc:  # keep serving later orders whatever went wrong with this one
                result = self._abort(order, f"{type(exc).__name__}: {exc}")
            self._close_view()
            self._job = None
            self._answer(job, result)
        if self.p["exit_when_done"] and not self._stopping:
            self.get_logger().info("done; shutting down (exit_when_done)")
            self.done.set()

    def pack(self, order: Order, count: int) -> OrderResult:
        """Pack one order, journalling each item as it lands; resume it if its journal says it was
        cut short; refuse a used order id."""
        p = self.cfg
        order_id = order.order_id or time.strftime(f"order_%Y%m%d_%H%M%S_{count}")
        if problem := order_id_problem(order_id):
            return self._refuse(order_id, problem)
        report = ReportFolder(p["report_dir"], order_id, self.box)
        folder = report.path
        journal = OrderJournal(folder, self._journal_problem)
        t0 = time.perf_counter()
        self._wait(
            lambda: self.state, p["sim_ready_timeout_s"], "scene state from the simulator (is sim_node up?)"
        )
        later: dict[int, PackedItem] = {}  # items journalled after the first one missing
        journal.discard_torn_header()  # the order's own record cut short: nothing packed, a new order
        if journal.exists():
            try:
                previous = journal.read()
                record = previous.record()
            except JournalError as exc:
                return self._refuse(order_id, str(exc))
            if previous.finished or previous.order != tuple(order.items):
                return self._refuse(
                    order_id, f"order id {order_id!r} was used before (see {folder}): give the order a new id"
                )
            if previous.pending_intent is not None and not self._sim_restarted(
                previous.header.get("generation", "")
            ):
                previous, record = self._reconcile_intent(order_id, journal, previous, record)
            header, start = previous.header, previous.next_index
            if not self._sim_restarted(header.get("generation", "")) and (
                why := self._box_differs(order_id, previous, record)
            ):
                return self._refuse(
                    order_id,
                    f"not resumed: the box is not the one its journal describes ({why}); "
                    "send the order with a new order_id to pack it into a new box",
                    tuple(previous.items),
                    str(folder.resolve()),
                )
            items = [i for i in previous.items if i.index < start]
            later = {i.index: i for i in previous.items if i.index > start}
            self.record.reset_items, self.record.releases = record.reset_items, list(record.releases)
            self._record_complete, self._box_order = previous.record_complete, order_id
            self.get_logger().warning(
                f"order {order_id}: resuming after item {start}/{len(order.items)} from {journal.path}"
                + (f" ({len(later)} item(s) after it journalled already)" if later else "")
            )
        elif folder.exists() and any(folder.iterdir()):
            return self._refuse(order_id, f"{folder} already holds a report: give the order a new id")
        else:
            self._box_order = order_id  # from here on the box is this order's (a resume of another is not)
            if p["reset_before_order"]:
                self._reset_box(order_id)
            assert self.state is not None
            header = {
                "order_id": order_id,
                "items": list(order.items),
                "reset": self._reset_text(),
                "reset_items": list(p["reset_items"]) if p["reset_before_order"] else [],
                "generation": self.state.generation,
                "started": time.time(),
                "box_record": record_json(self.record, self._record_complete),
            }
            journal.start(header)
            items = []
            start = 0
        self._packing = (order_id, folder, items)
        self._open_view(order_id, folder)
        self.get_logger().info(f"order {order_id}: {len(order.items)} items -> {folder}")
        heatmaps: list[tuple[int, str, PointCloud2]] = []
        restarted = lambda: self._sim_restarted(header["generation"])  # noqa: E731

        def place(index: int, name: str) -> PackedItem:
            if index in later:  # packed before the order was cut short: in the box and the journal
                return later[index]
            self._before_drop = lambda command: journal.add_intent(index, command)  # write-ahead
            try:
                item, heatmap = self.pack_item(order_id, index, name)
            finally:
                self._before_drop = None
            if heatmap is not None:
                heatmaps.append((index, name, heatmap))
            if (why := restarted()) and item.placed:  # it went into a box that is no longer this order's
                item = failed_item(order_id, index, self.library.spec(name), f"lost: {why}", item.total_s)
            return item

        def landed(index: int, item: PackedItem) -> None:
            items.append(item)
            if later.get(index) is item:
                return
            if self._verifier() is None and item.placed:  # (the verifier records its own releases)
                self.record.release(item.item, item.x, item.y, item.yaw)
            self._publish_markers(executed=(item.x, item.y, item.yaw) if item.placed else None)
            self._view_step(item)
            journal.add_item(item)
            try:  # the journal holds the item; the report is written again after the order
                report.write(order.items, items, {"seconds": time.perf_counter() - t0})
            except OSError as exc:
                self.get_logger().warning(f"order {order_id}: report not written at item {index + 1}: {exc}")
            self.item_result_pub.publish(to_msg(item))
            self._feedback(item, index + 1, len(order.items))
            self.health.count("items_placed" if item.placed else "items_not_placed")
            if item.placed:
                self.get_logger().info(describe_item(item))
            else:
                self.health.problem(describe_item(item))
                self.get_logger().error(describe_item(item))

        # why the rest of the order is not packed: the simulator restarted, the box is full
        _, stop = pack_order(
            order.items,
            place,
            start=start,
            stop_before=lambda: restarted() or self._cancelled(),
            stop_after=lambda item: restarted() or box_full(item) or self._cancelled(),
            not_packed=lambda i, name, why: (
                later.get(i) or failed_item(order_id, i, self.library.spec(name), f"not packed: {why}", 0.0)
            ),
            on_item=landed,
        )
        seconds = time.perf_counter() - t0
        # Figures after the order, so drawing them never adds to an item's latency. What cannot be
        # written (a full disk) is named in the answer; it never undoes what was packed.
        figures: list[str] = []
        unwritten: list[str] = []  # figures an OSError kept from being written
        for index, name, msg in heatmaps:
            try:
                figures.append(self._heatmap_figure(report, index, name, msg))
                self._view_figure(index, figures[-1])
            except OSError as exc:
                unwritten.append(f"step {index + 1}: {exc}")
        try:
            final = self._final_figure(report, items)
            figures += final
            if final and items:
                self._view_figure(items[-1].index, final[0], "figure/packed_box")
        except OSError as exc:
            unwritten.append(f"packed box: {exc}")
        figures = [f for f in figures if f]
        meta = {
            "checkpoint": self.prediction.checkpoint if self.prediction else "",
            "reset": header["reset"],
            "retries": self.cfg["retries"],  # the settings this order ran with
            "heatmap_png": self.cfg["heatmap_png"],
            "seconds": seconds,
            "figures": figures,
            "stopped": stop,
        }
        not_written = [f"{len(unwritten)} figure(s) not written ({unwritten[0]})"] if unwritten else []
        try:
            report_md = str(report.write(order.items, items, meta))
        except OSError as exc:
            report_md = f"not written ({exc})"
            not_written.append(f"the report not written ({exc}); every item is in {journal.path}")
        completed = all(i.placed for i in items)
        try:
            journal.finish({"completed": completed, "seconds": seconds, "stopped": stop})
        except OSError as exc:
            not_written.append(f"the journal not finished ({exc})")
        if not_written:
            self.health.problem(f"order {order_id}: " + "; ".join(not_written))
            self.get_logger().error(f"order {order_id}: " + "; ".join(not_written))
        result = OrderResult(
            order_id=order_id,
            items=tuple(items),
            completed=completed,
            report_dir=str(folder.resolve()),
            seconds=seconds,
            error="; ".join([stop] * bool(stop) + not_written),
            cancelled=stop == CANCELLED,
        )
        self.order_result_pub.publish(to_msg(result))
        self.get_logger().info(
            f"order {order_id}: {sum(i.placed for i in items)}/{len(items)} placed, "
            f"{sum(i.placed and i.stable for i in items)} stable, in {seconds:.1f} s"
            + (f", incomplete: {stop}" if stop else "")
            + f"; report {report_md}"
        )
        return result

    def _reset_text(self) -> str:
        p = self.cfg
        return f"seed {p['reset_seed']}, items {list(p['reset_items'])}" if p["reset_before_order"] else "no"

    def _reset_box(self, order_id: str) -> None:
        """Reset the simulated box; a refused reset (items that do not fit) aborts the order."""
        p = self.cfg
        t = self._now()
        request = ResetRequest(
            seed=p["reset_seed"], items=tuple(p["reset_items"]), request_id=f"{order_id}/reset"
        )
        answer = self._call(self.reset_client, to_msg(request), p["state_timeout_s"], "sim_node", "the reset")
        state = from_msg(answer.state, SceneState)
        if state.error:
            raise OrderRefused(state.error)
        self._state_after(t, p["state_timeout_s"], "scene state after the reset")
        self.record.reset(request.items)
        self._publish_markers()
        self._record_complete = True

    def _journal_problem(self, text: str) -> None:
        """A damaged journal line (and what was done about it): logged and on /diagnostics."""
        self.health.problem(text)
        self.get_logger().warning(text)

    def _box_differs(self, order_id: str, journal: JournalState, record: BoxRecord) -> str:
        """Why the box is not the one the journal of ``order_id`` describes, or "": this packer
        reset or packed it for another order since, or the current scene cloud does not show what
        the journal recorded (``order_journal.box_problem``)."""
        if self._box_order not in (None, order_id):
            return f"this packer has reset or packed the box for order {clip(self._box_order, 60)!r} since"
        try:
            twin = BoxTwin.build(self._current_scene_xyz(), record, self.library, self.box)
        except WaitTimeout as exc:
            if self._stopping:
                raise
            return f"cannot check it: {exc}"
        except (CloudFormatError, ValueError) as exc:
            return f"cannot check it: {exc}"
        problem = box_problem(twin, journal.record_complete)
        if not problem and self._verifier() is not None:  # the first item's twin refines from here
            self.twin_verifier.last_twin = twin
        return problem

    def _current_scene_xyz(self) -> np.ndarray:
        """The scene cloud of the box as it is now (not older than the latest scene state)."""

        def current() -> PointCloud2 | None:
            msg, state = self.scene_cloud, self.state
            if msg is None or state is None:
                return None
            return msg if stamp_seconds(msg.header.stamp) >= state.stamp - STAMP_TOLERANCE_S else None

        return msg_to_cloud(
            self._wait(current, self.cfg["state_timeout_s"], "the scene cloud of the box")
        ).xyz

    def _reconcile_intent(
        self, order_id: str, journal: OrderJournal, previous: JournalState, record: BoxRecord
    ) -> tuple[JournalState, BoxRecord]:
        """A drop journalled as an intent with no result (killed between the drop and its record):
        the item found in the scene cloud where the twin looks for it is journalled as packed; not
        found, it is placed again (``order_journal.recovered_item``). Only when this packer has not
        reset or packed the box for another order since (then the resume is refused anyway)."""
        intent = previous.pending_intent
        assert intent is not None
        if self._box_order not in (None, order_id):
            return previous, record
        with_intent = BoxRecord(record.reset_items, [*record.releases])
        with_intent.release(intent.item, intent.x, intent.y, intent.yaw)
        what = (
            f"order {order_id}: item {intent.index + 1} ({intent.item}) was commanded to "
            f"({intent.x:+.3f}, {intent.y:+.3f}) before the packer stopped"
        )
        try:
            twin = BoxTwin.build(self._current_scene_xyz(), with_intent, self.library, self.box)
        except (WaitTimeout, CloudFormatError, ValueError) as exc:
            if self._stopping:
                raise
            self.get_logger().warning(f"{what}; cannot look for it: {exc}")
            return previous, record  # the box check that follows refuses a box it cannot read
        item = recovered_item(order_id, intent, twin, self.library, self.box)
        if item is None:
            self.get_logger().warning(f"{what}; not in the box: placing it again")
            return previous, record
        self.get_logger().warning(f"{what}; {item.error}: journalled as packed")
        journal.add_item(item)
        previous = journal.read()
        return previous, previous.record()

    def _sim_restarted(self, generation: str) -> str:
        state = self.state
        if state is not None and generation and state.generation and state.generation != generation:
            return (
                f"the simulator restarted (generation {generation} -> {state.generation}): "
                "the box is no longer the one this order packed"
            )
        return ""

    def _refuse(
        self,
        order_id: str,
        reason: str,
        items: tuple[PackedItem, ...] = (),
        report_dir: str = "",
        what: str = "refused",
    ) -> OrderResult:
        """Answer an order that cannot run (or go on), on the result topic its sender waits on."""
        line = f"order {clip(order_id, 60)!r} {what}: {reason}"
        self.health.problem(line)
        self.get_logger().error(line)
        result = OrderResult(
            order_id=order_id, items=items, completed=False, report_dir=report_dir, seconds=0.0, error=reason
        )
        self.order_result_pub.publish(to_msg(result))
        return result

    def _abort(self, order: Order, reason: str) -> OrderResult:
        """Answer an order cut short by an unexpected error: with the items it had packed (they
        are in the box) and its report folder if the report is there; its journal is not finished,
        so the same order sent again with the same id resumes after the last journalled item."""
        if self._packing is None:  # before its first item: nothing packed
            return self._refuse(order.order_id, f"aborted: {reason}", what="stopped")
        order_id, folder, items = self._packing
        kept = (folder / "report.md").is_file()
        where = f" (report and journal in {folder}; send the order again with this id to resume)"
        return self._refuse(
            order_id,
            f"aborted after {len(items)} of {len(order.items)} items: {reason}" + (where if kept else ""),
            tuple(items),
            str(folder.resolve()) if kept else "",
            what="stopped",
        )

    def _prediction_for(self, item_stamp: float, scene_stamp: float) -> AffordancePrediction | None:
        """The prediction for the item cloud of ``item_stamp`` on a scene at least as new, if here."""
        pr = self.prediction
        if (
            pr is None
            or pr.item_stamp < item_stamp - STAMP_TOLERANCE_S
            or pr.scene_stamp < scene_stamp - STAMP_TOLERANCE_S
        ):
            return None
        return pr

    # --- the placement loop's CellClient over the cell's topics and services ----------------------

    def item_spec(self, name: str) -> ItemSpec:
        return self.library.spec(name)

    def scene_items(self) -> list[SceneItem]:
        state = self.state
        assert state is not None  # pack() waited for the simulator's first state
        self._scene_stamp = state.stamp
        return [SceneItem.from_state(s.to_dict()) for s in state.items]

    def predict(self, name: str, request_id: str, seed: int) -> Prediction:
        """Present the item and wait for a prediction on this scene and this item's cloud (asked
        again if none comes: the affordance node may be restarting). The wait for the prediction
        starts once the simulator has published the cloud, so a slow presentation (a mesh item
        prepared the first time) never counts against the affordance node, and each message names
        the node that was slow. ``seed`` is the affordance node's."""
        attempts = self.cfg["prediction_attempts"]
        t0 = time.perf_counter()
        verifier = self._verifier()
        for attempt in range(1, attempts + 1):
            t_present = time.perf_counter()
            try:  # no simulator to present the item: this item fails and the order goes on
                answer = self._call(
                    self.present_client,
                    to_msg(ItemRequest(item=name, request_id=request_id)),
                    self.cfg["present_timeout_s"],
                    "sim_node",
                    f"present {name}",
                )
            except WaitTimeout as exc:
                if self._stopping:
                    raise
                raise PlacementFailed(str(exc)) from exc
            if not answer.accepted:
                raise PlacementFailed(answer.error or f"sim_node refused to present {name}")
            presented_s = time.perf_counter() - t_present
            item_stamp = time_to_seconds(answer.item_stamp)
            try:
                prediction = self._wait(
                    lambda t=item_stamp: self._prediction_for(t, self._scene_stamp),
                    self.cfg["prediction_timeout_s"],
                    f"prediction for {name} from affordance_node",
                )
            except WaitTimeout as exc:
                if self._stopping:
                    raise
                self.get_logger().warning(
                    f"{exc} (attempt {attempt}/{attempts}; sim_node presented the item in "
                    f"{presented_s:.1f} s): is affordance_node running?"
                )
                continue
            wanted = self.cfg["heatmap_png"] or verifier is not None or self._view is not None
            self._step_heatmap = self._heatmap_for(prediction) if wanted else None
            scene_xyz = self._scene_xyz_for(prediction) if verifier is not None else None
            heatmap = self._decoded_heatmap(self._step_heatmap) if verifier is not None else None
            present_s = max(time.perf_counter() - t0 - prediction.seconds, 0.0)
            return Prediction(
                prediction.candidates,
                prediction.seconds,
                present_s,
                prediction.checkpoint,
                heatmap=heatmap,
                scene_xyz=scene_xyz,
            )
        raise PlacementFailed(f"no prediction from affordance_node after {attempts} attempt(s)")

    def place(self, command: PlacementCommand) -> PlacementResult:
        """Command the drop and wait for its result (and, if the item stays, the new scene state);
        the command is journalled first (the intent: a kill before its result leaves it there)."""
        if self._before_drop is not None:
            self._before_drop(command)
        self._publish_markers(executed=(command.x, command.y, command.yaw))
        t_command = self._now()
        try:
            answer = self._call(
                self.place_client, to_msg(command), self.cfg["place_timeout_s"], "sim_node", "the placement"
            )
            result = from_msg(answer.result, PlacementResult)
            if result.kept:
                self._state_after(t_command, self.cfg["state_timeout_s"], "scene state after the placement")
        except WaitTimeout as exc:
            if self._stopping:
                raise
            raise PlacementFailed(str(exc)) from exc
        except PayloadError as exc:
            raise PlacementFailed(f"sim_node's answer to the placement: {exc}") from exc
        return result

    def pack_item(self, order_id: str, index: int, name: str) -> tuple[PackedItem, PointCloud2 | None]:
        """One item through algorithm 1; the heatmap cloud its prediction came with."""
        t0 = time.perf_counter()
        self._step_heatmap = None
        try:
            step = place_item(
                self,
                index,
                name,
                retries=self.cfg["retries"],
                request_id=f"{order_id}/{index}",
                on_unstable=self.get_logger().warning,
                verifier=self._verifier(),
            )
            item = step.packed_item(order_id)
        except PlacementFailed as exc:
            item = failed_item(order_id, index, self.library.spec(name), str(exc), time.perf_counter() - t0)
        return item, self._step_heatmap if self.cfg["heatmap_png"] else None

    def _publish_markers(self, executed: tuple[float, float, float] | None = None) -> None:
        """The box as the cell knows it on pack/packer/markers (``pack_cell.markers``): its record,
        where this order's twin located the items, and with ``executed`` (x, y, yaw: the drop being
        made or made) this item's candidates and the twin's verdicts. Never fails an order."""
        try:
            verify = self._verifier() is not None
            twin = self.twin_verifier.last_twin if verify and self.record.releases else None
            step = executed is not None and self.prediction is not None
            self.markers_pub.publish(
                box_view(
                    self.box,
                    self.record,
                    self.library,
                    twin=twin,
                    candidates=self.prediction.candidates if step and self.prediction else (),
                    verification=self.twin_verifier.last if step and verify else None,
                    executed=executed,
                    stamp=self.get_clock().now().to_msg(),
                )
            )
        except Exception as exc:  # a picture never stops the cell
            self.get_logger().warning(f"markers not published: {type(exc).__name__}: {exc}")

    # --- the 3D view (pack_cell.cell_view): never fails an order -------------------------------------

    def _open_view(self, order_id: str, folder: Path) -> None:
        self._view, self._viewed = None, (None, None)
        path = free_path(folder) if self.cfg["view_recording"] else None
        if path is None and not self.cfg["view_url"]:
            return
        try:
            self._view = CellView(order_id, self.box, path=path, url=self.cfg["view_url"])
        except Exception as exc:  # rerun-sdk missing, a bad url: the order packs without a view
            self.get_logger().warning(f"order {order_id}: no 3D view: {type(exc).__name__}: {exc}")
            return
        self.get_logger().info(f"order {order_id}: 3D view -> {path or ''} {self.cfg['view_url']}".rstrip())

    def _view_step(self, item: PackedItem) -> None:
        """The step of ``item``: the scene cloud now (after its drop), the heatmap and candidates of
        its prediction (if this step had one), the item where the packer placed it."""
        view = self._view
        if view is None:
            return
        try:
            msg, prediction = self._step_heatmap, self.prediction
            msg = None if msg is self._viewed[0] else msg  # an item not packed had no prediction
            prediction = None if msg is None and prediction is self._viewed[1] else prediction
            self._viewed = (msg or self._viewed[0], prediction or self._viewed[1])
            heatmap = None
            if msg is not None:
                cloud = msg_to_cloud(msg, fields=("affordance",))
                heatmap = (cloud.xyz, cloud.fields["affordance"])
            scene = None
            try:  # the cloud of the state after the drop (published with it), else the latest
                scene_msg = self._wait(self._scene_cloud_now, 2.0, "the scene cloud after the drop")
            except WaitTimeout:
                scene_msg = self.scene_cloud
            if scene_msg is not None:
                cloud = msg_to_cloud(scene_msg)
                scene = (cloud.xyz, cloud.rgb)
            spec = self.library.spec(item.item)
            view.step(
                item,
                size=spec.size,
                colors=spec.colors,
                scene=scene,
                heatmap=heatmap,
                candidates=prediction.candidates if prediction is not None else (),
            )
        except Exception as exc:  # a picture never stops the cell
            what = f"{type(exc).__name__}: {exc}"
            self.get_logger().warning(f"3D view: step {item.index + 1} not logged: {what}")

    def _scene_cloud_now(self) -> PointCloud2 | None:
        msg, state = self.scene_cloud, self.state
        if msg is None or state is None:
            return None
        return msg if stamp_seconds(msg.header.stamp) >= state.stamp - STAMP_TOLERANCE_S else None

    def _view_figure(self, index: int, png: str, entity: str = "figure/step") -> None:
        if self._view is not None and png:
            try:
                self._view.figure(index, png, entity)
            except Exception as exc:
                self.get_logger().warning(f"3D view: figure {png} not logged: {type(exc).__name__}: {exc}")

    def _close_view(self) -> None:
        view, self._view = self._view, None
        if view is not None:
            try:
                view.close()
            except Exception as exc:
                self.get_logger().warning(f"3D view not closed cleanly: {type(exc).__name__}: {exc}")

    # --- figures -------------------------------------------------------------------------------------

    def _heatmap_for(self, prediction: AffordancePrediction) -> PointCloud2 | None:
        """The heatmap cloud the prediction came from (published just before it), if it arrives."""

        def matching() -> PointCloud2 | None:
            for stamp, msg in self.heatmaps.items():
                if abs(stamp - prediction.scene_stamp) < STAMP_TOLERANCE_S:
                    return msg
            return None

        try:
            return self._wait(matching, 2.0, "heatmap cloud")
        except WaitTimeout as exc:
            if self._stopping:
                raise
            self.get_logger().warning(f"no heatmap figure for this step: {exc}")
            return None

    def _decoded_heatmap(self, msg: PointCloud2 | None) -> Heatmap | None:
        """The heatmap cloud as a Heatmap (the twin picks its candidates from it); None if absent."""
        if msg is None:
            return None
        try:
            cloud = msg_to_cloud(msg, fields=("affordance", "yaw"))
            return Heatmap.from_point_scores(cloud.xyz, cloud.fields["affordance"], cloud.fields["yaw"])
        except (CloudFormatError, ValueError, KeyError) as exc:
            self.get_logger().warning(f"the twin checks the prediction's own candidates: {exc}")
            return None

    def _scene_xyz_for(self, prediction: AffordancePrediction) -> np.ndarray:
        """The scene cloud the prediction was made on (the twin is built from it)."""

        def matching() -> PointCloud2 | None:
            msg = self.scene_cloud
            if (
                msg is not None
                and abs(stamp_seconds(msg.header.stamp) - prediction.scene_stamp) < STAMP_TOLERANCE_S
            ):
                return msg
            return None

        try:
            return msg_to_cloud(self._wait(matching, 2.0, "the scene cloud of the prediction")).xyz
        except (WaitTimeout, CloudFormatError) as exc:
            if self._stopping:
                raise
            raise PlacementFailed(f"cannot verify: {exc}") from exc

    def _heatmap_figure(self, report: ReportFolder, index: int, name: str, msg: PointCloud2) -> str:
        """One step's heatmap as a PNG ("" with a warning if the cloud cannot be drawn)."""
        try:
            cloud = msg_to_cloud(msg, fields=("affordance", "yaw"))
            fields = cloud.fields
            return str(
                report.heatmap_png(index, name, cloud.xyz, fields["affordance"], fields["yaw"], cloud.rgb)
            )
        except (CloudFormatError, ValueError, KeyError) as exc:
            self.get_logger().warning(f"no heatmap figure for step {index + 1}: {exc}")
            return ""

    def _final_figure(self, report: ReportFolder, items: list[PackedItem]) -> list[str]:
        with self._cond:
            msg, state = self.scene_cloud, self.state
        if msg is None or state is None:
            return []
        try:
            cloud = msg_to_cloud(msg)
            return [str(report.packed_box_png(cloud.xyz, cloud.rgb, state.items, items))]
        except (CloudFormatError, ValueError) as exc:
            self.get_logger().warning(f"no packed-box figure: {exc}")
            return []

    def close(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        self.orders.put(None)
        self._worker.join(timeout=5.0)


def main(args: list[str] | None = None) -> int:
    return run_node(PackerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
