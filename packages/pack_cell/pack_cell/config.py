"""The cell's configuration file (config/cell.yaml): the box, the thesis order, launch arguments.

One file that both bring-ups read, so the order, the box and the node parameters are written
once: ``pack_cell`` (the venv bring-up) and ``launch/pack_cell.launch.py`` (ROS installs).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from pack_affordance.inference.defaults import PlacementSettings
from pack_cell.placement_loop import RETRIES
from pack_msgs_py.box import BoxSpec

NODES = ("sim_node", "affordance_node", "packer_node", "camera_node", "recorder_node")

CODE_DEFAULTS: dict[str, Any] = {"retries": RETRIES}
"""Launch arguments whose default is the node's own (written once, in code): cell.yaml may leave
their ``default`` out, and then the bring-ups and the evaluation get this one."""


class CellConfigError(ValueError):
    """The config file is missing a section or holds a wrong value; the message names it."""


@dataclass(frozen=True)
class Argument:
    """A launch argument (and pack_cell option): a default and, where it has them, its choices."""

    name: str
    default: Any
    description: str
    choices: tuple[str, ...] | None = None


@dataclass(frozen=True)
class CellConfig:
    box: BoxSpec
    thesis_order: tuple[str, ...]
    arguments: dict[str, Argument]
    node_parameters: dict[str, dict[str, Any]]
    path: str = ""

    def defaults(self) -> dict[str, Any]:
        return {name: a.default for name, a in self.arguments.items()}

    @property
    def retries(self) -> int:
        """The packer's retries after an unstable drop (the ``retries`` launch argument)."""
        return int(self.arguments["retries"].default) if "retries" in self.arguments else RETRIES

    def placement_settings(self) -> PlacementSettings:
        """The scoring settings the affordance node gets from this config (its defaults with the
        config's ``nodes: affordance_node:`` overrides), for the in-process cell and the evaluation."""
        try:
            return PlacementSettings.from_parameters(self.node_parameters["affordance_node"])
        except (TypeError, ValueError) as exc:
            raise CellConfigError(f"{self.path}: nodes: affordance_node: {exc}") from exc


def default_config_path() -> Path:
    """The shipped config (inside the package, so a venv and a colcon install find it alike)."""
    return Path(str(resources.files("pack_cell") / "config" / "cell.yaml"))


def _section(data: Mapping[str, Any], key: str, kind: type, path: str) -> Any:
    if key not in data:
        raise CellConfigError(f"{path}: missing section {key!r}")
    value = data[key]
    if not isinstance(value, kind):
        raise CellConfigError(f"{path}: {key!r} must be a {kind.__name__}, got {type(value).__name__}")
    return value


def parse_cell_config(data: Any, path: str = "<config>") -> CellConfig:
    """Validate a loaded YAML document into a CellConfig."""
    if not isinstance(data, Mapping):
        raise CellConfigError(f"{path}: the file must be a mapping with box, thesis_order, arguments, nodes")
    try:
        box = BoxSpec.from_mapping(_section(data, "box", Mapping, path))
    except (TypeError, ValueError) as exc:
        raise CellConfigError(f"{path}: box: {exc}") from exc
    order = tuple(str(i) for i in _section(data, "thesis_order", list, path))
    arguments: dict[str, Argument] = {}
    for name, spec in _section(data, "arguments", Mapping, path).items():
        if not isinstance(spec, Mapping) or ("default" not in spec and name not in CODE_DEFAULTS):
            raise CellConfigError(f"{path}: argument {name!r} needs a default")
        default = spec["default"] if "default" in spec else CODE_DEFAULTS[name]
        choices = tuple(str(c) for c in spec["choices"]) if "choices" in spec else None
        if choices is not None and str(default) not in choices:
            raise CellConfigError(f"{path}: argument {name!r}: default {default!r} not in {choices}")
        arguments[name] = Argument(name, default, str(spec.get("description", "")), choices)
    nodes = _section(data, "nodes", Mapping, path)
    unknown = sorted(set(nodes) - set(NODES))
    if unknown:
        raise CellConfigError(f"{path}: unknown node(s) {unknown}; the cell's nodes are {list(NODES)}")
    node_parameters = {n: dict(nodes.get(n) or {}) for n in NODES}
    config = CellConfig(box, order, arguments, node_parameters, path)
    config.placement_settings()  # a bad override of the scoring settings fails here, named
    return config


def load_cell_config(path: str | Path | None = None) -> CellConfig:
    """Read and validate the cell config (default: the shipped one)."""
    p = Path(path) if path else default_config_path()
    if not p.is_file():
        raise CellConfigError(f"cell config {p} does not exist")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise CellConfigError(f"{p}: not valid YAML: {exc}") from exc
    return parse_cell_config(data, str(p))
