"""pack_topic: a small stand-in for ``ros2 topic`` (list, echo, hz, info) that runs from the venv alone.

ros2cli is not on PyPI, so a machine with only the ROS 2 wheels has no ``ros2 topic``. This tool
covers what an integrator needs to look at the cell's topics:

* ``pack_topic list [-t]``: topic names (and types), like ``ros2 topic list``.
* ``pack_topic echo TOPIC [--once] [--count N] [--timeout S] [--qos auto|reliable|best_effort]``:
  the type is read from the graph (waiting up to ``--timeout`` for the topic to appear), the message
  class imported from its type string, the subscription's QoS matched to the publishers (a latched,
  transient-local publisher delivers its last sample), and each message printed as YAML the way
  ``ros2 topic echo`` prints it, ``---`` after each message.
* ``pack_topic hz TOPIC [--window N] [--duration S]``: the receive rate, once a second, in
  ``ros2 topic hz``'s format.
* ``pack_topic info TOPIC``: type, publisher and subscription counts, and each endpoint's QoS.

Topic names resolve as ros2 resolves them: a relative name in the tool node's namespace, the root
one unless ``--ros-args -r __ns:=/cell_a`` says otherwise (``pack/scene/cloud`` ->
``/pack/scene/cloud``); everything from ``--ros-args`` on is passed to rclpy (remaps, domain
settings, log levels). Ctrl-C ends any command with status 0 and no traceback; an unknown topic (after
``--timeout``), a topic with more than one type, or a type whose package is not importable ends it with
one line on stderr and status 1.

The YAML: ``rosidl_runtime_py`` (where ``ros2 topic echo`` gets ``message_to_yaml``) is not among
the PyPI wheels, so ``message_to_yaml`` here walks the message itself, field by field in the order
of the class's ``get_fields_and_field_types()`` (the order of the .msg file, as ``__slots__``),
into plain dicts, lists and scalars, and dumps them with PyYAML (a dependency of rclpy) with the
settings rosidl_runtime_py uses (block style, unsorted keys, no line wrapping). So nested messages
are indented mappings, sequences are ``- `` lists, floats read ``0.5``, ``1.0e-05``, ``.nan``,
``.inf``, byte fields are character strings (``"\\0"``), and strings YAML would misread are quoted.
Two deliberate differences from ros2: large arrays are summarised (a sensor_msgs/PointCloud2's
``data`` as ``<N bytes>``, any other numeric array of more than 32 elements as its element type,
length and first 8 elements: ``<float32[1000]> [0.5, 1.0, ...]``), and strings are never truncated
(ros2 cuts them at 128 characters unless ``--full-length``), so a JSON payload is shown whole.
"""

from __future__ import annotations

import argparse
import array
import importlib
import math
import re
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from .node_support import run_node
from .qos import sensor_data_qos

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

__all__ = [
    "SUMMARY_HEAD",
    "SUMMARY_OVER",
    "TopicToolError",
    "choose_qos",
    "import_message_type",
    "main",
    "message_to_plain",
    "message_to_yaml",
    "rate_statistics",
]

SUMMARY_OVER = 32
"""A numeric array with more elements than this is summarised (length and first elements)."""

SUMMARY_HEAD = 8
"""How many first elements a summarised array shows."""

DEFAULT_TIMEOUT_S = 5.0
"""How long echo, hz and info wait for the topic (and its publishers) to appear on the graph."""

DEFAULT_SPIN_TIME_S = 2.0
"""How long list waits for discovery. ros2cli waits 0.5 s without its daemon, but a participant
here is now and then found only after 1.5-2 s (Fast DDS, measured on this host)."""

NODE_NAME_WAIT_S = 2.0
"""How long info waits for the names of the nodes behind a topic's endpoints."""

MAX_DOMAIN_ID = 232
"""The highest ROS_DOMAIN_ID DDS can map to UDP ports (Fast DDS exits the process beyond it)."""

_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"

DEFAULT_WINDOW = 10000
"""hz's default window, in messages (ros2 topic hz's default)."""

_NUMERIC = frozenset(
    {
        "float",
        "double",
        "long double",
        "char",
        "octet",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
    }
)
_MSG_TYPE_NAMES = {"float": "float32", "double": "float64", "long double": "float128", "octet": "byte"}
"""IDL names (get_fields_and_field_types) -> the .msg names a summary shows."""
_SEQUENCE = re.compile(r"^sequence<(.+?)(?:, ?\d+)?>$")
_ARRAY = re.compile(r"^(.+)\[\d+\]$")


class TopicToolError(RuntimeError):
    """A problem the tool reports on one line with exit status 1 (unknown topic, unimportable type)."""


# --- message -> YAML (pure, no DDS) ----------------------------------------------------------


def _element_type(field_type: str) -> str:
    """The element type of a sequence or array type string ('sequence<uint8>' -> 'uint8')."""
    for pattern in (_SEQUENCE, _ARRAY):
        match = pattern.match(field_type)
        if match:
            return match.group(1)
    return field_type


def _is_message(value: Any) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def _is_pointcloud2(msg: Any) -> bool:
    cls = type(msg)
    return cls.__name__ == "PointCloud2" and cls.__module__.startswith("sensor_msgs.msg")


def _number_text(value: Any) -> str:
    if isinstance(value, bytes):  # an octet
        return str(value[0]) if value else "0"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)  # nan, inf, -inf
    return str(value)


def _summary(values: Any, element: str) -> str:
    head = values[:SUMMARY_HEAD]
    head = head.tolist() if hasattr(head, "tolist") else list(head)
    text = ", ".join(_number_text(v) for v in head)
    return f"<{_MSG_TYPE_NAMES.get(element, element)}[{len(values)}]> [{text}, ...]"


def _plain_value(value: Any, field_type: str) -> Any:
    if _is_message(value):
        return message_to_plain(value)
    if isinstance(value, bytes):  # octet: printed as characters, as rosidl_runtime_py does
        return "".join(chr(c) for c in value)
    if isinstance(value, (list, tuple, array.array)) or hasattr(value, "tolist"):
        if not hasattr(value, "__len__"):  # a numpy scalar
            return value.item()
        element = _element_type(field_type)
        if element in _NUMERIC and len(value) > SUMMARY_OVER:
            return _summary(value, element)
        items = value.tolist() if hasattr(value, "tolist") else list(value)
        return [_plain_value(v, element) for v in items]
    return value


def message_to_plain(msg: Any) -> dict[str, Any]:
    """A ROS message as plain dicts, lists and scalars, fields in their .msg order, large arrays
    summarised (see the module docstring); what ``message_to_yaml`` dumps."""
    out: dict[str, Any] = {}
    cloud = _is_pointcloud2(msg)
    for name, field_type in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if cloud and name == "data":
            out[name] = f"<{len(value)} bytes>"
        else:
            out[name] = _plain_value(value, field_type)
    return out


def message_to_yaml(msg: Any) -> str:
    """The message as ``ros2 topic echo`` prints it (without the ``---`` that follows it).

    Written here because rosidl_runtime_py is not available from PyPI: the message is walked
    field by field from its class's ``get_fields_and_field_types()`` (``message_to_plain``) and
    dumped with PyYAML as rosidl_runtime_py does (block style, fields unsorted, no wrapping).
    """
    import yaml

    return yaml.dump(
        message_to_plain(msg),
        Dumper=yaml.SafeDumper,
        allow_unicode=True,
        width=sys.maxsize,
        default_flow_style=False,
        sort_keys=False,
    )


# --- types, QoS, rates (no DDS) --------------------------------------------------------------


def import_message_type(type_name: str) -> type:
    """The message class of a type string: 'sensor_msgs/msg/PointCloud2' -> sensor_msgs.msg.PointCloud2
    ('pkg/Name' is read as 'pkg/msg/Name'). Raises TopicToolError naming the type and the package."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise TopicToolError(f"not a message type: {type_name!r} (expected 'package/msg/Name')")
    package, kind, name = parts
    module_name = f"{package}.{kind}"
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise TopicToolError(
            f"cannot import message type {type_name!r}: package {package!r} is not importable "
            f"({exc}); install its Python package in this venv"
        ) from None
    cls = getattr(module, name, None)
    if cls is None or not hasattr(cls, "get_fields_and_field_types"):
        raise TopicToolError(
            f"cannot import message type {type_name!r}: {module_name} has no message {name!r}"
        )
    return cls


def choose_qos(
    publisher_qos: Sequence[QoSProfile], reliability: str = "auto"
) -> tuple[QoSProfile, list[str]]:
    """The subscription profile for echo, and notes on mixed publishers, as ros2 topic echo chooses it.

    Start from the sensor-data profile (best effort, volatile, depth 5: it matches every publisher);
    when every publisher is reliable, subscribe reliably; when every publisher is transient local
    (latched), subscribe transient local, so the last sample is delivered. ``reliability``
    ("reliable" or "best_effort") overrides the reliability only; the durability always follows
    the publishers (a transient-local subscription would not match a volatile publisher).
    """
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    profile = sensor_data_qos()
    notes: list[str] = []
    if publisher_qos:
        reliable = [q.reliability == ReliabilityPolicy.RELIABLE for q in publisher_qos]
        latched = [q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in publisher_qos]
        if all(reliable):
            profile.reliability = ReliabilityPolicy.RELIABLE
        elif any(reliable):
            notes.append("some publishers are best effort: subscribing best effort")
        if all(latched):
            profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
        elif any(latched):
            notes.append("some publishers are volatile: subscribing volatile (no latched last sample)")
    if reliability == "reliable":
        profile.reliability = ReliabilityPolicy.RELIABLE
    elif reliability == "best_effort":
        profile.reliability = ReliabilityPolicy.BEST_EFFORT
    elif reliability != "auto":
        raise ValueError(f"reliability must be auto, reliable or best_effort, got {reliability!r}")
    return profile, notes


def rate_statistics(arrivals: Sequence[float]) -> tuple[float, float, float, float, int] | None:
    """(rate Hz, min, max and std dev of the intervals in s, window in messages) of arrival times,
    computed as ros2 topic hz does (rate = 1 / mean interval); None with fewer than two arrivals."""
    if len(arrivals) < 2:
        return None
    deltas = [b - a for a, b in zip(list(arrivals)[:-1], list(arrivals)[1:])]
    mean = sum(deltas) / len(deltas)
    rate = 1.0 / mean if mean > 0 else 0.0
    std = math.sqrt(sum((d - mean) ** 2 for d in deltas) / len(deltas))
    return rate, min(deltas), max(deltas), std, len(arrivals)


def format_rate(stats: tuple[float, float, float, float, int]) -> str:
    rate, low, high, std, window = stats
    return (
        f"average rate: {rate:.3f}\n\tmin: {low:.3f}s max: {high:.3f}s std dev: {std:.5f}s window: {window}"
    )


# --- the commands (over DDS) -----------------------------------------------------------------


def _write(node: Any, text: str) -> None:
    """Print and flush; a closed pipe (``pack_topic echo x | head``) ends the command quietly."""
    import os

    try:
        sys.stdout.write(text)
        sys.stdout.flush()
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's last flush does not fail
        node.done.set()


def _endpoint_owner(info: Any) -> str:
    if info.node_name == _UNKNOWN_NODE:
        return "(unknown node)"
    namespace = info.node_namespace.rstrip("/")
    return f"{namespace}/{info.node_name}"


def _check_domain_id() -> None:
    """A ROS_DOMAIN_ID over 232 makes Fast DDS end the process while the node is created, with a
    message about port numbers; say what is wrong instead."""
    import os

    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if text.isdigit() and int(text) > MAX_DOMAIN_ID:
        raise TopicToolError(f"ROS_DOMAIN_ID={text} is over {MAX_DOMAIN_ID}: DDS has no UDP ports for it")


def _policy_name(policy: Any) -> str:
    return getattr(policy, "name", str(policy))


def _make_tool_node() -> Node:
    import os

    from rclpy.node import Node

    node = Node(f"_pack_topic_{os.getpid()}", start_parameter_services=False, enable_rosout=False)
    node.done = threading.Event()  # run_node stops spinning once it is set
    return node


def _wait_for_topic(node: Any, topic: str, timeout_s: float, want_publishers: bool) -> tuple[str, list]:
    """The topic's single type and its publishers' endpoint infos, waiting for it on the graph.

    With ``want_publishers`` the wait goes on (to the same deadline) until a publisher is seen, so
    echo picks the QoS of the publishers rather than of a subscriber that was discovered first.
    """
    deadline = time.monotonic() + timeout_s
    types: list[str] = []
    while True:
        types = dict(node.get_topic_names_and_types()).get(topic, [])
        publishers = node.get_publishers_info_by_topic(topic) if types else []
        if types and (publishers or not want_publishers):
            break
        if time.monotonic() >= deadline:
            if types:
                break
            raise TopicToolError(
                f"unknown topic {topic!r}: not on the ROS graph within {timeout_s:g} s "
                "(check the name, the namespace and ROS_DOMAIN_ID)"
            )
        time.sleep(0.05)
    if len(types) > 1:
        raise TopicToolError(f"topic {topic!r} has more than one type ({', '.join(types)}); cannot echo it")
    return types[0], publishers


def _cmd_list(node: Any, args: argparse.Namespace) -> None:
    from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

    time.sleep(max(0.0, args.spin_time))  # discovery runs in rmw's threads
    for name, types in sorted(node.get_topic_names_and_types()):
        if topic_or_service_is_hidden(name) and not args.include_hidden_topics:
            continue
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    sys.stdout.flush()
    node.done.set()


def _cmd_info(node: Any, args: argparse.Namespace) -> None:
    topic = node.resolve_topic_name(args.topic)
    type_name, _ = _wait_for_topic(node, topic, args.timeout, want_publishers=False)
    # An endpoint is discovered before the name of its node (which travels on a topic of its own):
    # give the names a moment to arrive.
    settle = time.monotonic() + min(args.timeout, NODE_NAME_WAIT_S)
    while True:
        publishers = node.get_publishers_info_by_topic(topic)
        subscriptions = node.get_subscriptions_info_by_topic(topic)
        unnamed = any(e.node_name == _UNKNOWN_NODE for e in (*publishers, *subscriptions))
        if not unnamed or time.monotonic() >= settle:
            break
        time.sleep(0.05)
    lines = [f"Type: {type_name}"]
    for title, endpoints in (("Publisher", publishers), ("Subscription", subscriptions)):
        lines.append(f"{title} count: {len(endpoints)}")
        for info in endpoints:
            qos = info.qos_profile
            lines.append(
                f"  {_endpoint_owner(info)}: reliability {_policy_name(qos.reliability)}, "
                f"durability {_policy_name(qos.durability)}"
            )
    print("\n".join(lines), flush=True)
    node.done.set()


def _cmd_echo(node: Any, args: argparse.Namespace) -> None:
    topic = node.resolve_topic_name(args.topic)
    type_name, publishers = _wait_for_topic(node, topic, args.timeout, want_publishers=True)
    msg_class = import_message_type(type_name)
    profile, notes = choose_qos([p.qos_profile for p in publishers], args.qos)
    if not publishers:
        notes.append(f"no publisher on {topic} yet: subscribing best effort, volatile")
    for note in notes:
        print(f"pack_topic: {note}", file=sys.stderr, flush=True)
    limit = 1 if args.once else args.count
    received = [0]

    def on_message(msg: Any) -> None:
        if node.done.is_set():
            return
        _write(node, message_to_yaml(msg) + "---\n")
        received[0] += 1
        if limit is not None and received[0] >= limit:
            node.done.set()

    node.create_subscription(msg_class, topic, on_message, profile)


def _cmd_hz(node: Any, args: argparse.Namespace) -> None:
    topic = node.resolve_topic_name(args.topic)
    type_name, _ = _wait_for_topic(node, topic, args.timeout, want_publishers=False)
    msg_class = import_message_type(type_name)
    arrivals: deque[float] = deque(maxlen=max(2, args.window))
    seen = [0, 0]  # messages received, messages at the last print
    started = time.monotonic()

    def on_message(_raw: bytes) -> None:
        arrivals.append(time.monotonic())
        seen[0] += 1

    def tick() -> None:
        if seen[0] >= 2:
            if seen[0] == seen[1]:
                _write(node, "no new messages\n")
            else:
                _write(node, format_rate(rate_statistics(arrivals)) + "\n")
            seen[1] = seen[0]
        if args.duration is not None and time.monotonic() - started >= args.duration - 0.05:
            if seen[0] < 2:
                print(
                    f"pack_topic: {seen[0]} message(s) on {topic} in {args.duration:g} s: no rate",
                    file=sys.stderr,
                    flush=True,
                )
            node.done.set()

    # Raw: the rate needs no deserialisation (a cloud would cost more than its arrival). Best
    # effort and volatile, as ros2 topic hz subscribes: it matches every publisher.
    node.create_subscription(msg_class, topic, on_message, sensor_data_qos(), raw=True)
    period = 1.0 if args.duration is None else max(0.05, min(1.0, args.duration))
    node.create_timer(period, tick)


_COMMANDS = {"list": _cmd_list, "info": _cmd_info, "echo": _cmd_echo, "hz": _cmd_hz}


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _non_negative_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pack_topic",
        description="Look at ROS 2 topics without ros2cli: list, echo, hz, info. "
        "Arguments from --ros-args on go to rclpy.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="{list,echo,hz,info}")

    p = commands.add_parser("list", help="topic names (with -t: and types)")
    p.add_argument("-t", "--show-types", action="store_true", help="show each topic's type(s)")
    p.add_argument("-a", "--include-hidden-topics", action="store_true", help="list hidden topics too")
    p.add_argument(
        "--spin-time",
        type=_non_negative_float,
        default=DEFAULT_SPIN_TIME_S,
        help=f"seconds to wait for discovery (default {DEFAULT_SPIN_TIME_S:g})",
    )

    timeout_help = f"seconds to wait for the topic to appear on the graph (default {DEFAULT_TIMEOUT_S:g})"
    p = commands.add_parser("echo", help="print each message as YAML")
    p.add_argument("topic", help="topic name; a relative one resolves in the node's (root) namespace")
    p.add_argument("--once", action="store_true", help="print one message, then exit")
    p.add_argument("--count", type=_positive_int, default=None, help="print N messages, then exit")
    p.add_argument("--timeout", type=_non_negative_float, default=DEFAULT_TIMEOUT_S, help=timeout_help)
    p.add_argument(
        "--qos",
        choices=("auto", "reliable", "best_effort"),
        default="auto",
        help="reliability of the subscription; auto (default) matches the publishers, "
        "durability always does (a latched publisher's last sample is delivered)",
    )

    p = commands.add_parser("hz", help="print the receive rate once a second")
    p.add_argument("topic")
    p.add_argument(
        "--window",
        type=_positive_int,
        default=DEFAULT_WINDOW,
        help=f"messages the statistics cover (default {DEFAULT_WINDOW})",
    )
    p.add_argument("--duration", type=_non_negative_float, default=None, help="exit after S seconds")
    p.add_argument("--timeout", type=_non_negative_float, default=DEFAULT_TIMEOUT_S, help=timeout_help)

    p = commands.add_parser("info", help="type, publishers and subscriptions with their QoS")
    p.add_argument("topic")
    p.add_argument("--timeout", type=_non_negative_float, default=DEFAULT_TIMEOUT_S, help=timeout_help)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pack_topic``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        from rclpy.utilities import remove_ros_args

        args = build_parser().parse_args(remove_ros_args(["pack_topic", *argv])[1:])
        command = _COMMANDS[args.command]
        try:
            _check_domain_id()
        except TopicToolError as exc:
            print(f"[FATAL] {exc}", file=sys.stderr)
            return 1

        def make_node() -> Node:
            node = _make_tool_node()
            try:
                command(node, args)
            except BaseException:
                node.destroy_node()
                raise
            return node

        # run_node: Ctrl-C / SIGTERM stop it with status 0, a failure before spinning (an unknown
        # topic, an unimportable type) is one line on stderr and status 1.
        return run_node(make_node, args=["pack_topic", *argv])
    except KeyboardInterrupt:  # Ctrl-C while rclpy was still starting
        return 0


if __name__ == "__main__":
    sys.exit(main())
