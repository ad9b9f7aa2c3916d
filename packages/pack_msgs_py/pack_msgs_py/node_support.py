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

__all__ = ["Param", "declare_parameters", "run_node", "stamp_seconds"]


@dataclass(frozen=True)
class Param:
    """One node parameter. ``array_of`` types an empty-list default (str, int or float).

    ``read_only``: the node reads it only at start-up or configure time, so a later SetParameters
    is refused (rather than accepted and silently ignored); a launch override still sets it.
    """

    name: str
    default: Any
    description: str
    array_of: type | None = None
    read_only: bool = False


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


def run_node(make_node: Callable[[], Node], args: Sequence[str] | None = None, threads: int = 1) -> int:
    """main() of a node executable. ``threads > 1`` spins a MultiThreadedExecutor (for nodes whose
    callbacks must keep running while another waits). The node's ``close()``, if it has one, runs
    before the node is destroyed (worker threads, files)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor

    rclpy.init(args=list(args) if args is not None else None)
    node = None
    status = 0
    try:
        node = make_node()
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # a start-up failure: one clear line, exit status 1
        if node is None:
            print(f"[FATAL] {exc}", file=sys.stderr)
            status = 1
        else:
            raise
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status
