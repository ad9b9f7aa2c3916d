"""The launch file, checked statically (launch_ros is not installable here): every Node it starts is
an installed executable, and every parameter it sets is one that node declares."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "packages/pack_affordance/launch/pack_cell.launch.py"
NODE_MODULES = {
    ("pack_sim", "sim_node"): "pack_sim.sim_node",
    ("pack_affordance", "affordance_node"): "pack_affordance.affordance_node",
    ("pack_affordance", "packer_node"): "pack_affordance.packer_node",
    ("pack_perception", "camera_node"): "pack_perception.camera_node",
}


def _nodes() -> list[dict]:
    tree = ast.parse(LAUNCH.read_text())
    found = []
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, "id", None) == "Node":
            kw = {k.arg: k.value for k in call.keywords}
            params: set[str] = set()
            for d in ast.walk(kw.get("parameters", ast.List(elts=[]))):
                if isinstance(d, ast.Dict):
                    params |= {k.value for k in d.keys if isinstance(k, ast.Constant)}
            found.append(
                {"package": kw["package"].value, "executable": kw["executable"].value, "parameters": params}
            )
    return found


def test_launch_file_starts_every_node_of_the_cell() -> None:
    assert LAUNCH.name.endswith("launch.py") and "def generate_launch_description" in LAUNCH.read_text()
    assert {(n["package"], n["executable"]) for n in _nodes()} == set(NODE_MODULES)


@pytest.mark.parametrize("node", _nodes(), ids=lambda n: n["executable"])
def test_launch_nodes_are_entry_points_with_declared_parameters(node: dict) -> None:
    import importlib

    setup = (ROOT / "packages" / node["package"] / "setup.py").read_text()
    module = NODE_MODULES[(node["package"], node["executable"])]
    assert re.search(rf'"{node["executable"]} = {re.escape(module)}:main"', setup)
    declared = {p.name for p in importlib.import_module(module).PARAMETERS}
    assert node["parameters"] <= declared, node["parameters"] - declared


@pytest.mark.parametrize("module", sorted(set(NODE_MODULES.values())))
def test_readme_documents_every_node_parameter(module: str) -> None:
    import importlib

    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index(f"`{module.rsplit('.', 1)[-1]}`:\n") :]
    for p in importlib.import_module(module).PARAMETERS:
        assert f"| `{p.name}` |" in section, f"{module}: parameter {p.name} missing from the README"
