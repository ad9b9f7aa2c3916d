"""Which nodes the cell starts, with which parameters and remappings: the launch file's logic, ROS-free.

``ros2 launch pack_cell pack_cell.launch.py`` and the venv bring-up ``pack_cell`` both call
``cell_nodes`` with the launch arguments, so both start the same nodes with the same parameters;
and the logic is tested here without launch_ros (which has no wheel for a venv).

scene_source sim            sim_node renders the scene cloud
scene_source bag            camera_node replays a ROS 2 bag of PointCloud2 as the scene cloud
scene_source realsense_bag  camera_node replays a RealSense .bag recording (depth + colour)
scene_source topic          camera_node conditions a live driver cloud (e.g. realsense2_camera)

With a camera source, sim_node still presents items and executes placements, but its own scene
cloud is remapped to /pack/sim/scene_cloud, so the affordance node sees only the camera's.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from pack_cell.config import Argument, CellConfig, CellConfigError
from pack_msgs_py.box import box_parameters
from pack_msgs_py.names import SCENE_CLOUD_TOPIC

SIM_SCENE_CLOUD_TOPIC = "pack/sim/scene_cloud"
"""Where sim_node's own rendered cloud goes while a camera provides the scene cloud."""

CAMERA_SOURCES = ("bag", "realsense_bag", "topic")


@dataclass(frozen=True)
class NodeLaunch:
    """One node to start: the executable, its node name, its parameters and remappings."""

    package: str
    executable: str
    parameters: dict[str, Any]
    remappings: tuple[tuple[str, str], ...] = field(default=())
    namespace: str = ""  # "" = the root namespace; else an absolute namespace such as /cell_a

    @property
    def name(self) -> str:
        return self.executable

    @property
    def module(self) -> str:
        """The Python module of the executable (``python -m`` in the venv bring-up)."""
        return f"{self.package}.{self.executable}"


def argument_value(argument: Argument, value: Any) -> Any:
    """A launch argument's value with its default's type: launch hands over strings, which are
    read as YAML the way launch_ros reads parameter values ('[a, b]' is a list, '3' an int)."""
    parsed = value
    if isinstance(value, str) and not isinstance(argument.default, str):
        try:
            parsed = yaml.safe_load(value) if value.strip() else type(argument.default)()
        except yaml.YAMLError as exc:
            raise CellConfigError(f"argument {argument.name}: cannot read {value!r}: {exc}") from exc
    if isinstance(argument.default, list):
        parsed = [] if parsed is None else parsed
        if isinstance(parsed, str):
            parsed = [s for s in parsed.split(",") if s]
        if not isinstance(parsed, list):
            raise CellConfigError(f"argument {argument.name} must be a list, got {value!r}")
        parsed = [str(v) for v in parsed]
    elif isinstance(argument.default, bool) or isinstance(argument.default, int):
        if type(parsed) is not type(argument.default):
            raise CellConfigError(
                f"argument {argument.name} must be {type(argument.default).__name__}, got {value!r}"
            )
    elif isinstance(argument.default, str):
        parsed = str(parsed)
    if argument.choices is not None and str(parsed) not in argument.choices:
        raise CellConfigError(
            f"argument {argument.name} must be one of {list(argument.choices)}, got {value!r}"
        )
    return parsed


def _path(value: str) -> str:
    """A file argument as an absolute path ('' stays ''): the nodes may run in another folder."""
    return str(Path(value).expanduser().resolve()) if value else ""


def resolve_arguments(config: CellConfig, values: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Defaults overridden by ``values``; unknown names and wrong values are errors."""
    values = dict(values or {})
    unknown = sorted(set(values) - set(config.arguments))
    if unknown:
        raise CellConfigError(f"unknown launch argument(s) {unknown}; known: {sorted(config.arguments)}")
    return {name: argument_value(a, values.get(name, a.default)) for name, a in config.arguments.items()}


def namespace_of(value: str) -> str:
    """'' or an absolute ROS namespace ('cell_a' -> '/cell_a'); a bad name is an error."""
    text = str(value).strip().strip("/")
    if not text:
        return ""
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*", text):
        raise CellConfigError(
            f"namespace {value!r} is not a ROS namespace (letters, digits, _ and /, starting with a letter)"
        )
    return "/" + text


def cell_nodes(config: CellConfig, values: Mapping[str, Any] | None = None) -> list[NodeLaunch]:
    """The cell's nodes for these launch arguments (defaults from the config)."""
    v = resolve_arguments(config, values)
    namespace = namespace_of(v.get("namespace", ""))
    source, box = v["scene_source"], box_parameters(config.box)
    fixed = config.node_parameters

    def params(node: str, **own: Any) -> dict[str, Any]:
        return {**fixed[node], **own}

    from_sim = source == "sim"
    items = {"catalogue": _path(v["catalogue"]), "ycb_root": _path(v["ycb_root"])}
    nodes = [
        NodeLaunch(
            "pack_sim",
            "sim_node",
            params("sim_node", seed=v["seed"], scene_items=v["scene_items"], **items, **box),
            () if from_sim else ((SCENE_CLOUD_TOPIC, SIM_SCENE_CLOUD_TOPIC),),
        )
    ]
    if source in ("bag", "realsense_bag"):
        nodes.append(
            NodeLaunch(
                "pack_perception",
                "camera_node",
                params("camera_node", source=source, bag_path=v["bag_path"], seed=v["seed"], **box),
            )
        )
    elif source == "topic":
        nodes.append(
            NodeLaunch(
                "pack_perception",
                "camera_node",
                params("camera_node", source="topic", input_topic=v["camera_topic"], seed=v["seed"], **box),
            )
        )
    nodes.append(
        NodeLaunch(
            "pack_affordance",
            "affordance_node",
            # A camera streams scene clouds newer than the item: pair them anyway.
            params(
                "affordance_node",
                checkpoint=v["checkpoint"],
                device=v["device"],
                seed=v["seed"],
                item_must_follow_scene=from_sim,
                **box,
            ),
        )
    )
    nodes.append(
        NodeLaunch(
            "pack_cell",
            "packer_node",
            params(
                "packer_node",
                order=v["order"],
                order_id=v["order_id"],
                report_dir=v["report_dir"],
                reset_seed=v["seed"],
                reset_items=v["scene_items"],
                retries=v["retries"],
                view_recording=bool(v.get("view_recording", False)),  # (a config copy made before it)
                **items,
                **box,
            ),
        )
    )
    if v["record"]:  # first, so that it subscribes before the others publish
        nodes.insert(
            0, NodeLaunch("pack_cell", "recorder_node", params("recorder_node", bag_path=recording_path(v)))
        )
    return [replace(n, namespace=namespace) for n in nodes]


def recording_path(v: Mapping[str, Any]) -> str:
    """Where ``record`` puts the bag: beside the reports, named by the start-up order, or, with no
    start-up order (goals later), by the time the cell started."""
    name = v["order_id"] if v["order"] else time.strftime("cell_%Y%m%d_%H%M%S")
    return str(Path(_path(v["report_dir"])) / "recordings" / name)
