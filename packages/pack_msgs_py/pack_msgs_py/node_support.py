"""What every node of the cell does the same way: declared parameters, main(), stamps as seconds.

Parameters are declared from a table of ``Param`` rows (name, default, description), so each
node's parameters read like documentation and ``ros2 param describe`` shows the description.
``run_node`` is the main() of every executable: init, spin, clean shutdown on Ctrl-C or an
external shutdown, and a start-up failure (bad checkpoint, unknown item) reported on one line
with exit status 1 instead of a traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.node import Node

__all__ = [
    "Health",
    "Param",
    "declare_parameters",
    "guarded",
    "guarded_service",
    "publish_health",
    "run_node",
    "stamp_seconds",
]


@dataclass(frozen=True)
class Param:
    """One node parameter. ``array_of`` types an empty-list default (str, int or float).

    ``read_only``: the node reads it only at start-up or configure time, so a later SetParameters
    is refused (rather than accepted and silently ignored); a launch override still sets it.
    ``limits``: (low, high) for a number; rclpy refuses a value outside them, at start-up and on
    SetParameters, and ``ros2 param describe`` shows them.
    """

    name: str
    default: Any
    description: str
    array_of: type | None = None
    read_only: bool = False
    limits: tuple[float, float] | None = None


def _descriptor(param: Param) -> Any:
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType

    arrays = {
        str: ParameterType.PARAMETER_STRING_ARRAY,
        int: ParameterType.PARAMETER_INTEGER_ARRAY,
        float: ParameterType.PARAMETER_DOUBLE_ARRAY,
    }
    kwargs: dict[str, Any] = {"description": param.description, "read_only": param.read_only}
    if param.array_of is not None:
        kwargs["type"] = arrays[param.array_of]
    if param.limits is not None:
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange

        low, high = param.limits
        if isinstance(param.default, bool) or not isinstance(param.default, (int, float)):
            raise ValueError(f"parameter {param.name!r}: limits need a number default")
        if isinstance(param.default, int):
            kwargs["integer_range"] = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        else:
            kwargs["floating_point_range"] = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    return ParameterDescriptor(**kwargs)


def declare_parameters(node: Node, params: Sequence[Param]) -> dict[str, Any]:
    """Declare every parameter and return their values (overrides from the command line or YAML).

    An empty-list default is declared by type (rclpy would otherwise type ``[]`` as a byte array and
    refuse a string-array override); its value reads back as ``[]`` when nothing overrides it.
    """
    from rclpy.parameter import Parameter

    array_types = {str: Parameter.Type.STRING_ARRAY, int: Parameter.Type.INTEGER_ARRAY}
    array_types[float] = Parameter.Type.DOUBLE_ARRAY
    values: dict[str, Any] = {}
    for p in params:
        if isinstance(p.default, (list, tuple)) and not p.default:
            if p.array_of is None:
                raise ValueError(f"parameter {p.name!r}: an empty-list default needs array_of")
            value = node.declare_parameter(p.name, array_types[p.array_of], _descriptor(p)).value
            values[p.name] = list(value) if value is not None else []
        else:
            value = node.declare_parameter(p.name, p.default, _descriptor(p)).value
            values[p.name] = list(value) if isinstance(value, (list, tuple)) else value
    return values


def stamp_seconds(stamp: Any) -> float:
    """A builtin_interfaces/Time as float seconds (how the JSON payloads carry stamps)."""
    return int(stamp.sec) + int(stamp.nanosec) * 1e-9


def preload(*modules: str) -> None:
    """Import slow optional modules (open3d: most of a second) while the node starts, so its first
    message does not pay for them and a Ctrl-C landing during that message cannot leave one
    half-imported (which ends the process with status 1). A module that is missing is left to the
    code that uses it to report."""
    import importlib

    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:
            pass


SPIN_POLL_S = 0.1
"""How often the spin loop looks for a stop request between callbacks (Ctrl-C's latency)."""


def run_node(make_node: Callable[[], Node], args: Sequence[str] | None = None, threads: int = 1) -> int:
    """main() of a node executable. ``threads > 1`` spins a MultiThreadedExecutor (for nodes whose
    callbacks must keep running while another waits). The node's ``close()``, if it has one, runs
    before the node is destroyed (worker threads, files). A node that ends by itself (the packer's
    ``exit_when_done``) sets its ``done`` attribute, a threading.Event: the same orderly stop.

    Ctrl-C and SIGTERM stop the spin loop, and the main thread then takes everything down in order:
    executor, node (its worker threads first), context. rclpy's own handlers shut the context
    down from a signal thread of their own while the node's threads may still be in the middle of
    rcl calls: the likely cause of a node that exited with status 1 (a traceback) once in CI and
    of one that segfaulted at Ctrl-C once (neither reproduced here). A second signal ends the
    process at once. A crash in native code still prints every thread's Python stack to stderr,
    so the node's log says where (``faulthandler``)."""
    import faulthandler
    import signal
    import threading

    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    if not faulthandler.is_enabled():
        faulthandler.enable(all_threads=True)
    ours = threading.current_thread() is threading.main_thread()  # signal.signal needs the main thread
    options = SignalHandlerOptions.NO if ours else SignalHandlerOptions.ALL
    rclpy.init(args=list(args) if args is not None else None, signal_handler_options=options)
    stop = threading.Event()
    spinning = False

    def on_signal(signum: int, frame: Any) -> None:
        if not spinning:  # still starting up: abandon the start
            raise KeyboardInterrupt
        stop.set()
        signal.signal(signum, signal.SIG_DFL)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)} if ours else {}
    node = None
    executor = None
    status = 0
    try:
        node = make_node()
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        done = getattr(node, "done", None)
        spinning = True
        while not stop.is_set() and not (isinstance(done, threading.Event) and done.is_set()) and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if node is None:  # a start-up failure: one clear line, exit status 1
            print(f"[FATAL] {exc}", file=sys.stderr)
            status = 1
        elif rclpy.ok():
            raise
        # else: something shut the context down while the executor was building its wait set,
        # where rclpy raises RCLError ('the given context is not valid') instead of
        # ExternalShutdownException: the same clean stop.
    finally:
        if executor is not None:
            # First: the executor's wait set holds the node's handles, and destroy_node would
            # wait for them forever.
            executor.shutdown(timeout_sec=5.0)
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return status


DIAGNOSTICS_TOPIC = "/diagnostics"
"""Absolute, as the ROS diagnostics aggregator and rqt_robot_monitor expect."""

RECENT_PROBLEM_S = 30.0
"""A problem older than this no longer raises the node's level (it stays in the values)."""


class Health:
    """What a node says about itself on /diagnostics, once a second: a heartbeat, counters, the
    last problem, and ERROR when a check fails (a worker thread that stopped), so a supervisor or
    an integrator sees a node that is up but no longer working. Thread-safe."""

    def __init__(self) -> None:
        import threading

        self._lock = threading.Lock()
        self.counters: dict[str, int] = {}
        self.last_problem = ""
        self._problem_at = 0.0
        self.checks: list[Callable[[], str | None]] = []  # each: None, or why the node is broken

    def count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counters[key] = self.counters.get(key, 0) + n

    def problem(self, text: str) -> None:
        """A rejected input or a failed request (the node carries on): WARN for a while."""
        import time

        with self._lock:
            self.last_problem, self._problem_at = text, time.monotonic()
            self.counters["problems"] = self.counters.get("problems", 0) + 1

    def status(self) -> tuple[int, str, dict[str, str]]:
        """(level 0 OK / 1 WARN / 2 ERROR, message, values)."""
        import time

        broken = [why for check in self.checks if (why := check())]
        with self._lock:
            values = {k: str(v) for k, v in sorted(self.counters.items())}
            values["last_problem"] = self.last_problem
            recent = self.last_problem and time.monotonic() - self._problem_at < RECENT_PROBLEM_S
            last = self.last_problem
        if broken:
            return 2, "; ".join(broken), values
        if recent:
            return 1, last, values
        return 0, "ok", values


def publish_health(node: Node, health: Health, period_s: float = 1.0) -> Any:
    """Publish ``health`` on /diagnostics every ``period_s`` (a DiagnosticArray with one status named
    after the node); returns the timer."""
    import time

    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
    started = time.monotonic()
    beats = [0]

    def beat() -> None:
        try:
            level, message, values = health.status()
            beats[0] += 1
            values = {"heartbeat": str(beats[0]), "uptime_s": f"{time.monotonic() - started:.0f}", **values}
            msg = DiagnosticArray()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.status = [
                DiagnosticStatus(
                    level=bytes([level]),
                    name=node.get_fully_qualified_name(),
                    message=message[:500],
                    hardware_id="packing_cell",
                    values=[KeyValue(key=k, value=v) for k, v in values.items()],
                )
            ]
            publisher.publish(msg)
        except Exception as exc:  # the heartbeat itself must never take the node down
            node.get_logger().error(f"diagnostics: {type(exc).__name__}: {exc}")

    return node.create_timer(period_s, beat)


def guarded(what: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a node's callback so that no exception ends the node: an unexpected one is logged
    (and reported on /diagnostics if the node has a ``health``) and the node carries on."""
    import functools

    def decorate(callback: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(callback)
        def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
            try:
                return callback(self, *args, **kwargs)
            except Exception as exc:
                message = f"{what}: unexpected {type(exc).__name__}: {exc}; still serving"
                health = getattr(self, "health", None)
                if health is not None:
                    health.problem(message)
                self.get_logger().error(message)
                return None

        return wrapper

    return decorate


def guarded_service(
    what: str, answer: Callable[[Any, Any, Any, str], Any]
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``guarded`` for a service callback, which must answer: an unexpected exception is logged
    (and on /diagnostics) and ``answer(node, request, response, message)`` fills the response with
    the reason, so the caller gets it instead of waiting for an answer that never comes."""
    import functools

    def decorate(callback: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(callback)
        def wrapper(self: Any, request: Any, response: Any) -> Any:
            try:
                return callback(self, request, response)
            except Exception as exc:
                message = f"{what}: unexpected {type(exc).__name__}: {exc}"
                health = getattr(self, "health", None)
                if health is not None:
                    health.problem(message)
                self.get_logger().error(message + "; still serving")
                return answer(self, request, response, message)

        return wrapper

    return decorate
