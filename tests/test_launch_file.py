"""The launch plan and the launch file.

launch and launch_ros have no wheels for a venv, so the launch file is loaded here against small
stand-ins of the four launch classes it uses, with the semantics a ROS install applies: declared
arguments with their defaults and choices (a value outside the choices is refused), argument
values read from the launch context, and an OpaqueFunction evaluated at launch time. What it
returns is compared with the plan, which the venv bring-up runs for real in the DDS tests.
"""

from __future__ import annotations

import importlib
import importlib.util
import re
import sys
import types
from pathlib import Path
from typing import Any

import pytest

from pack_affordance.inference.defaults import DEFAULT_SETTINGS
from pack_cell.bringup import nested, write_params_file
from pack_cell.config import CellConfigError, load_cell_config, parse_cell_config
from pack_cell.launch_plan import SIM_SCENE_CLOUD_TOPIC, cell_nodes
from pack_cell.placement_loop import RETRIES
from pack_msgs_py.names import SCENE_CLOUD_TOPIC

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "packages/pack_cell/launch/pack_cell.launch.py"
CONFIG = load_cell_config()
SOURCES = CONFIG.arguments["scene_source"].choices


class _Context:
    def __init__(self, values: dict[str, str]) -> None:
        self.launch_configurations = values


class _DeclareLaunchArgument:
    def __init__(self, name: str, default_value: str = "", description: str = "", choices=None) -> None:
        if choices is not None and default_value not in choices:
            raise ValueError(f"default {default_value!r} of {name} not in {choices}")
        self.name, self.default_value, self.description, self.choices = (
            name,
            default_value,
            description,
            choices,
        )


class _LaunchConfiguration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: _Context) -> str:
        return context.launch_configurations[self.name]


class _OpaqueFunction:
    def __init__(self, function) -> None:
        self.function = function


class _LaunchDescription:
    def __init__(self, entities: list) -> None:
        self.entities = entities


class _Node:
    def __init__(self, **kwargs: Any) -> None:
        self.kwargs = kwargs


def _load_launch_file(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    modules = {
        "launch": {"LaunchDescription": _LaunchDescription},
        "launch.actions": {
            "DeclareLaunchArgument": _DeclareLaunchArgument,
            "OpaqueFunction": _OpaqueFunction,
        },
        "launch.substitutions": {"LaunchConfiguration": _LaunchConfiguration},
        "launch_ros": {},
        "launch_ros.actions": {"Node": _Node},
    }
    for name, attrs in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("pack_cell_launch", LAUNCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _launch(monkeypatch: pytest.MonkeyPatch, **given: str) -> list[dict]:
    """What `ros2 launch pack_cell pack_cell.launch.py name:=value ...` would start."""
    description = _load_launch_file(monkeypatch).generate_launch_description()
    declared = {e.name: e for e in description.entities if isinstance(e, _DeclareLaunchArgument)}
    for name, value in given.items():
        arg = declared[name]  # an undeclared argument: KeyError, as launch refuses it
        if arg.choices is not None and value not in arg.choices:
            raise ValueError(f"{name}:={value} is not one of {arg.choices}")
    values = {name: given.get(name, a.default_value) for name, a in declared.items()}
    (opaque,) = [e for e in description.entities if isinstance(e, _OpaqueFunction)]
    return [n.kwargs for n in opaque.function(_Context(values))]


def test_launch_file_declares_every_config_argument_with_its_choices(monkeypatch) -> None:
    description = _load_launch_file(monkeypatch).generate_launch_description()
    declared = {e.name: e for e in description.entities if isinstance(e, _DeclareLaunchArgument)}
    assert set(declared) == {"config", *CONFIG.arguments}
    assert declared["scene_source"].choices == ["sim", "bag", "realsense_bag", "topic"]
    assert declared["order"].default_value == "[" + ", ".join(CONFIG.thesis_order) + "]"


@pytest.mark.parametrize("source", SOURCES)
def test_launch_file_starts_the_plan_for_each_scene_source(monkeypatch, source: str) -> None:
    bag = {"bag_path": "/data/box.bag"} if source in ("bag", "realsense_bag") else {}
    launched = _launch(monkeypatch, scene_source=source, order="[apple, lemon]", seed="3", **bag)
    plan = cell_nodes(CONFIG, {"scene_source": source, "order": ["apple", "lemon"], "seed": 3, **bag})
    assert [(n["package"], n["executable"]) for n in launched] == [(p.package, p.executable) for p in plan]
    for n, p in zip(launched, plan):
        assert n["parameters"] == [p.parameters] and n["remappings"] == list(p.remappings)
    executables = [p.executable for p in plan]
    assert ("camera_node" in executables) == (source != "sim")
    sim = plan[0]
    assert sim.remappings == (() if source == "sim" else ((SCENE_CLOUD_TOPIC, SIM_SCENE_CLOUD_TOPIC),))
    packer = next(p for p in plan if p.executable == "packer_node")
    assert packer.parameters["order"] == ["apple", "lemon"] and packer.parameters["reset_seed"] == 3
    affordance = next(p for p in plan if p.executable == "affordance_node")
    assert affordance.parameters["item_must_follow_scene"] is (source == "sim")


def test_namespace_puts_every_node_of_the_cell_in_it(monkeypatch) -> None:
    launched = _launch(monkeypatch, namespace="cell_a")
    assert {n["namespace"] for n in launched} == {"/cell_a"}
    assert {n.namespace for n in cell_nodes(CONFIG)} == {""}
    with pytest.raises(CellConfigError, match="not a ROS namespace"):
        cell_nodes(CONFIG, {"namespace": "cell a"})


def test_launch_file_refuses_an_unknown_scene_source(monkeypatch) -> None:
    with pytest.raises(ValueError, match="not one of"):
        _launch(monkeypatch, scene_source="kinect")
    with pytest.raises(CellConfigError, match="scene_source must be one of"):
        cell_nodes(CONFIG, {"scene_source": "kinect"})


def test_config_file_given_to_the_launch_file_sets_the_box_and_defaults(monkeypatch, tmp_path) -> None:
    text = (ROOT / "packages/pack_cell/pack_cell/config/cell.yaml").read_text()
    assert "box: {}" in text and "  affordance_node: {}" in text  # the shipped config: defaults
    text = (
        text.replace("box: {}", "box: {inner_x: 0.5}")
        .replace("default: pack_reports", "default: my_reports")
        .replace("  affordance_node: {}", "  affordance_node: {k: 7, yaws_deg: [0.0, 45.0]}")
    )
    (tmp_path / "cell.yaml").write_text(text)
    launched = _launch(monkeypatch, config=str(tmp_path / "cell.yaml"))
    for n in launched:
        if n["executable"] in ("sim_node", "packer_node", "camera_node"):
            assert n["parameters"][0]["box.inner_x"] == 0.5
    packer = next(n for n in launched if n["executable"] == "packer_node")
    assert packer["parameters"][0]["report_dir"] == "my_reports"
    assert packer["parameters"][0]["retries"] == RETRIES  # the argument's default is the node's
    affordance = next(n for n in launched if n["executable"] == "affordance_node")
    assert affordance["parameters"][0]["k"] == 7
    # the in-process cell and the evaluation score with what the node gets
    settings = load_cell_config(tmp_path / "cell.yaml").placement_settings()
    assert (settings.k, settings.yaws_deg) == (7, (0.0, 45.0))
    assert load_cell_config().placement_settings() == DEFAULT_SETTINGS


def test_a_bad_scoring_override_in_the_config_is_refused_by_name(tmp_path) -> None:
    text = (ROOT / "packages/pack_cell/pack_cell/config/cell.yaml").read_text()
    (tmp_path / "cell.yaml").write_text(text.replace("  affordance_node: {}", "  affordance_node: {k: 0}"))
    with pytest.raises(CellConfigError, match="affordance_node: k must be >= 1"):
        load_cell_config(tmp_path / "cell.yaml")


@pytest.mark.parametrize("source", SOURCES)
def test_planned_nodes_are_entry_points_and_set_only_declared_parameters(source: str) -> None:
    for node in cell_nodes(CONFIG, {"scene_source": source}):
        setup = (ROOT / "packages" / node.package / "setup.py").read_text()
        assert re.search(rf'"{node.executable} = {re.escape(node.module)}:main"', setup), node.module
        declared = {p.name for p in importlib.import_module(node.module).PARAMETERS}
        assert set(node.parameters) <= declared, set(node.parameters) - declared


def test_config_errors_name_the_problem() -> None:
    with pytest.raises(CellConfigError, match="missing section 'box'"):
        parse_cell_config({"thesis_order": [], "arguments": {}, "nodes": {}})
    bad = {"box": {"inner_x": -1}, "thesis_order": [], "arguments": {}, "nodes": {}}
    with pytest.raises(CellConfigError, match="box"):
        parse_cell_config(bad)
    with pytest.raises(CellConfigError, match="unknown node"):
        parse_cell_config({"box": {}, "thesis_order": [], "arguments": {}, "nodes": {"gripper_node": {}}})
    with pytest.raises(CellConfigError, match="unknown launch argument"):
        cell_nodes(CONFIG, {"colour": "red"})
    with pytest.raises(CellConfigError, match="seed must be int"):
        cell_nodes(CONFIG, {"seed": "three"})


def test_bringup_params_file_nests_dotted_names(tmp_path: Path) -> None:
    import yaml

    assert nested({"box.inner_x": 0.4, "seed": 1}) == {"box": {"inner_x": 0.4}, "seed": 1}
    path = write_params_file(tmp_path / "p.yaml", cell_nodes(CONFIG))
    assert not re.search(r"[&*]id\d", path.read_text())  # no anchors or aliases: rcl refuses them
    doc = yaml.safe_load(path.read_text())
    assert doc["/**/sim_node"]["ros__parameters"]["box"]["inner_z"] == CONFIG.box.inner_z
    assert doc["/**/packer_node"]["ros__parameters"]["order"] == list(CONFIG.thesis_order)


def test_bringup_params_file_is_read_by_rcl(tmp_path: Path) -> None:
    """What `--params-file` gives a node: rcl parses the file and the node sees typed values."""
    import rclpy
    from rclpy.context import Context

    path = write_params_file(tmp_path / "p.yaml", cell_nodes(CONFIG, {"scene_items": ["apple"]}))
    context = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path), "-r", "__ns:=/cell_a"], context=context)
    try:
        node = rclpy.create_node(
            "packer_node", context=context, automatically_declare_parameters_from_overrides=True
        )
        assert node.get_fully_qualified_name() == "/cell_a/packer_node"
        assert node.get_parameter("box.inner_x").value == CONFIG.box.inner_x
        assert list(node.get_parameter("order").value) == list(CONFIG.thesis_order)
        assert list(node.get_parameter("reset_items").value) == ["apple"]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
