"""The layout is the design: the numeric core imports without SAPIEN, and pack_affordance stands on
its own (no perception, no cell orchestration). Each check runs in a fresh interpreter, so no
module another test imported can hide a dependency."""

from __future__ import annotations

import json
import subprocess
import sys

PROBE = """
import importlib, json, pkgutil, sys
modules = {modules!r}
for package in {walk!r}:
    root = importlib.import_module(package)
    modules += [m.name for m in pkgutil.walk_packages(root.__path__, package + ".")]
for name in modules:
    importlib.import_module(name)
print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}})))
"""


def loaded_top_level(modules: list[str] = (), walk: list[str] = ()) -> set[str]:
    """Top-level packages in sys.modules after importing ``modules`` and every module under ``walk``."""
    code = PROBE.format(modules=list(modules), walk=list(walk))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return set(json.loads(res.stdout.splitlines()[-1]))


def test_rule_geometry_figures_and_judgement_import_without_sapien() -> None:
    loaded = loaded_top_level(
        [
            "pack_sim.plausibility",
            "pack_sim.geometry",
            "pack_sim.labels",
            "pack_sim.topview",
            "pack_msgs_py.box",
            "pack_msgs_py.poses",
            "pack_affordance.inference.heatmap_figure",
            "pack_cell.judgement",
            "pack_cell.order_report",
            "pack_cell.launch_plan",
        ]
    )
    assert "sapien" not in loaded
    assert "pack_cell" in loaded and "pack_sim" in loaded  # the probe did import them


def test_pack_affordance_imports_neither_perception_nor_the_cell_nor_sapien() -> None:
    loaded = loaded_top_level(walk=["pack_affordance"])
    assert "pack_affordance" in loaded
    assert not loaded & {"pack_perception", "pack_cell", "sapien", "open3d"}, loaded


def test_the_assets_import_without_sapien() -> None:
    assert "sapien" not in loaded_top_level(walk=["pack_sim.assets"])
