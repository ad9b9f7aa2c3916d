"""Fault cases of the cell, over DDS between separate processes on an isolated domain: what a careless
or hostile integrator does, and what the cell must do about it (issue: reliability)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from std_msgs.msg import String

from pack_msgs_py import SCENE_STATE_TOPIC, SceneState, from_string_msg, latched_qos

if TYPE_CHECKING:
    from cell_helpers import Listener

pytestmark = pytest.mark.dds
DDS_DOMAIN_ID = 140 + os.getpid() % 40  # 140..179 (test_msgs_dds uses 100..200 by pid too: rarely both)
pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures, on DDS_DOMAIN_ID


def _bringup(namespace: str, order: str, report_dir: Path, env: dict[str, str]) -> subprocess.Popen:
    argv = [sys.executable, "-m", "pack_cell.bringup", "--namespace", namespace, "--order", order]
    argv += ["--order-id", namespace, "--report-dir", str(report_dir), "--quiet", "--timeout", "400"]
    return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_two_cells_share_a_domain_without_cross_talk(
    tmp_path: Path, cell_env: dict[str, str], listener: Listener
) -> None:
    """Two whole cells at once on one ROS domain, in namespaces cell_a and cell_b: each sim holds
    only its own packer's items, each report only its own order."""
    states = {ns: listener.collect(String, f"/{ns}/{SCENE_STATE_TOPIC}", latched_qos()) for ns in ("a", "b")}
    orders = {"a": "apple,orange", "b": "chips_can"}
    procs = {ns: _bringup(ns, orders[ns], tmp_path / ns, cell_env) for ns in orders}
    deadline = time.monotonic() + 420
    while any(p.poll() is None for p in procs.values()) and time.monotonic() < deadline:
        listener.executor.spin_once(timeout_sec=0.1)
    outputs = {ns: p.communicate(timeout=30)[0] for ns, p in procs.items()}
    for ns, p in procs.items():
        assert p.returncode == 0, outputs[ns][-3000:]
    for ns, order in orders.items():
        report = json.loads((tmp_path / ns / ns / "results.json").read_text())
        assert [i["item"] for i in report["items"]] == order.split(",")
        last = from_string_msg(states[ns][-1], SceneState)
        assert sorted(i.name for i in last.items) == sorted(order.split(",")), (ns, last.items)
