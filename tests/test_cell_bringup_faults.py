"""pack_cell (the bring-up) when a node dies mid-order, over DDS between separate processes: the exit
status and the summary never claim an order that was not packed, and they name the node."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from pack_cell.bringup import NODE_DIED, how_it_ended
from pack_msgs_py import PACK_ITEM_RESULT_TOPIC, PackedItem, command_qos

if TYPE_CHECKING:
    from cell_helpers import Listener

pytestmark = pytest.mark.dds
DDS_DOMAIN_ID = 180 + os.getpid() % 20  # 180..199
pytest_plugins = ("cell_helpers",)

ORDER = ["apple", "lemon", "orange", "peach", "plum"]


def _child(parent: int, module: str) -> int:
    """The pid of the parent's child process running ``python -m module``."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == parent and module.encode() in cmdline:
            return int(entry.name)
    raise LookupError(f"no child of {parent} runs {module}")


@pytest.mark.parametrize(
    "node, module", [("affordance", "pack_affordance.affordance_node"), ("packer", "pack_cell.packer_node")]
)
def test_a_node_killed_mid_order_exits_non_zero_and_names_it(
    node: str, module: str, tmp_path: Path, cell_env: dict[str, str], listener: Listener
) -> None:
    """SIGKILL one node after the first item: pack_cell exits NODE_DIED, says which node and how it
    ended, and counts the items against the order (1/5, not 1/1)."""
    placed = listener.collect_payloads(PackedItem, PACK_ITEM_RESULT_TOPIC, command_qos())
    proc = subprocess.Popen(
        [sys.executable, "-m", "pack_cell.bringup", "--quiet", "--timeout", "400"]
        + ["--order", ",".join(ORDER), "--order-id", "killed", "--report-dir", str(tmp_path)],
        env=cell_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert listener.spin_until(lambda: bool(placed), 300.0), "no item was packed"
        os.kill(_child(proc.pid, module), signal.SIGKILL)
        out = proc.communicate(timeout=120)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == NODE_DIED, out[-3000:]
    assert f"{node} node killed by SIGKILL" in out, out[-3000:]
    done = json.loads((tmp_path / "killed" / "results.json").read_text())["summary"]["items"]
    assert done < len(ORDER) and f"/{len(ORDER)} items placed" in out, out[-3000:]


def test_exit_statuses_read_as_words() -> None:
    assert how_it_ended(-9) == "killed by SIGKILL"
    assert how_it_ended(1) == "exited with status 1"
    assert how_it_ended(None) == "still running"


def test_a_misspelt_item_is_refused_before_any_node_starts(tmp_path: Path, cell_env: dict[str, str]) -> None:
    """`--order apple,gelatine_box`: exit 1 with the name and the known ones, no node started (the
    packer's FATAL used to arrive while sim_node was still starting, which then crashed on exit)."""
    res = subprocess.run(
        [sys.executable, "-m", "pack_cell.bringup", "--order", "apple,gelatine_box"]
        + ["--report-dir", str(tmp_path), "--quiet"],
        env=cell_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 1, res.stdout + res.stderr
    assert "--order item 2 ('gelatine_box'): unknown item 'gelatine_box'; known items:" in res.stderr
    assert "gelatin_box" in res.stderr and not (tmp_path / "logs").exists()
