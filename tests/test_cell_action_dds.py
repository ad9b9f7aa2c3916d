"""The PackOrder action over DDS, from clients in other processes (issue 35): a plain rclpy script
that imports only pack_interfaces and the standard messages gets one feedback per item and the
order's result, and cancels a second order mid-way (its packed items stay in its report); goals
sent together are queued and packed in turn; a bad goal is answered with the field it got wrong;
`pack_order` prints each item and Ctrl-C cancels."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from action_msgs.msg import GoalStatus

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

pytestmark = pytest.mark.dds
pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures
ROOT = Path(__file__).resolve().parents[1]
PLAIN_CLIENT = ROOT / "scripts" / "pack_order_plain.py"


def _start_cell(cell: Cell, listener: Listener, reports: Path) -> object:
    cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    packer = cell.start("pack_cell.packer_node", report_dir=str(reports), verify=False)
    assert listener.spin_until(lambda: "ready" in cell.log(packer), 120.0), cell.log(packer)
    return packer


def _plain(env: dict[str, str], *args: str) -> list[dict]:
    """Run the plain client; its JSON lines."""
    done = subprocess.run(
        [sys.executable, str(PLAIN_CLIENT), *args], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]


def test_the_pack_order_action_from_other_processes(
    cell: Cell, listener: Listener, cell_env: dict[str, str], tmp_path: Path
) -> None:
    """One cell (its start-up is most of the cost) for the clients and the topic tool."""
    packer = _start_cell(cell, listener, tmp_path / "reports")
    tool = str(Path(sys.executable).parent / "pack_topic")
    hz = subprocess.Popen(  # it prints the rate each second while clouds come; Ctrl-C ends it
        [tool, "hz", "pack/scene/cloud", "--duration", "600"],
        env=cell_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    _plain_client_gets_feedback_per_item_and_cancels_an_order_mid_way(cell, packer, cell_env)
    hz.send_signal(signal.SIGINT)
    rate, _ = hz.communicate(timeout=60)
    assert hz.returncode == 0 and "average rate:" in rate, rate  # the scene cloud, once per change
    echo = subprocess.run(
        [tool, "echo", "pack/packer/result", "--once", "--timeout", "20"],
        env=cell_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert echo.returncode == 0, echo.stdout + echo.stderr
    assert "order_id: halted" in echo.stdout and "cancelled: true" in echo.stdout, echo.stdout
    assert "- order_id: halted" in echo.stdout and "item: orange" in echo.stdout  # its items, as YAML
    _goals_sent_together_queue_and_a_bad_goal_names_its_field(cell, packer, listener)
    _pack_order_prints_each_item_and_ctrl_c_cancels(cell_env)
    _no_json_strings_on_the_graph(listener)
    assert "Traceback" not in cell.log(packer)


def _no_json_strings_on_the_graph(listener: Listener) -> None:
    """Every topic of the running cell is typed (no std_msgs/String left), and its services and
    action are on the graph with their pack_interfaces types."""
    node = listener.main
    topics = dict(node.get_topic_names_and_types())
    cell_topics = {name: types for name, types in topics.items() if name.startswith("/pack/")}
    assert "/pack/scene/state" in cell_topics and "/pack/packer/result" in cell_topics, sorted(topics)
    assert not [n for n, types in cell_topics.items() if "std_msgs/msg/String" in types], cell_topics
    assert cell_topics["/pack/packer/item_result"] == ["pack_interfaces/msg/PackedItem"]
    services = dict(node.get_service_names_and_types())
    assert services["/pack/sim/place"] == ["pack_interfaces/srv/Place"]
    assert services["/pack/packer/pack_order/_action/send_goal"] == [
        "pack_interfaces/action/PackOrder_SendGoal"
    ]


def _plain_client_gets_feedback_per_item_and_cancels_an_order_mid_way(
    cell: Cell, packer: object, cell_env: dict[str, str]
) -> None:
    code = PLAIN_CLIENT.read_text()
    imported = {
        line.split()[1].split(".")[0] for line in code.splitlines() if line.startswith(("import ", "from "))
    }
    assert imported <= {"__future__", "argparse", "json", "sys", "rclpy", "action_msgs", "pack_interfaces"}

    lines = _plain(cell_env, "apple", "lemon", "sugar_box", "--order-id", "whole")
    feedback, (result,) = lines[:-1], lines[-1:]
    assert [(f["feedback"], f["done"], f["total"]) for f in feedback] == [
        ("apple", 1, 3),
        ("lemon", 2, 3),
        ("sugar_box", 3, 3),
    ], lines
    assert result["status"] == "succeeded" and result["completed"] and not result["cancelled"], result
    assert result["placed"] == ["apple", "lemon", "sugar_box"]

    lines = _plain(
        cell_env,
        "orange",
        "plum",
        "cracker_box",
        "pudding_box",
        "--order-id",
        "halted",
        "--cancel-after",
        "1",
    )
    result = lines[-1]
    assert result["status"] == "canceled" and result["cancelled"] and not result["completed"], lines
    placed = result["placed"]
    assert placed[:1] == ["orange"] and len(placed) < 4, lines  # stopped before the next item
    report = json.loads((Path(result["report_dir"]) / "results.json").read_text())
    assert [i["item"] for i in report["items"] if i["placed"]] == placed
    assert all("cancelled by its sender" in i["error"] for i in report["items"] if not i["placed"])
    assert "cancelled" in (Path(result["report_dir"]) / "report.md").read_text()


def _goals_sent_together_queue_and_a_bad_goal_names_its_field(
    cell: Cell, packer: object, listener: Listener
) -> None:
    first = listener.order(["apple", "lemon"], "first")
    second = listener.order(["plum"], "second")
    dropped = listener.order(["orange", "peach"], "dropped")
    bad = listener.order(["apple", "durian"], "bad")
    result, status = bad.result(60.0)  # answered at once, while the first is still packing
    assert status == GoalStatus.STATUS_ABORTED and not result.completed
    assert result.error.startswith("order rejected: order.items[1]: unknown item 'durian'"), result.error
    dropped.cancel()  # while it waits its turn: answered cancelled, nothing packed, no report
    gone, gone_status = dropped.result()
    assert (
        gone_status == GoalStatus.STATUS_CANCELED
        and gone.cancelled
        and gone.items == ()
        and not gone.report_dir
    )
    one, one_status = first.result()
    two, two_status = second.result()
    assert one.completed and two.completed and one_status == two_status == GoalStatus.STATUS_SUCCEEDED
    assert [i.item for i in first.feedback] == ["apple", "lemon"] and first.progress == [(1, 2), (2, 2)]
    assert [i.item for i in second.feedback] == ["plum"]
    log = cell.log(packer)
    assert log.index("order first:") < log.index("order second:"), log  # packed in turn


def _pack_order_prints_each_item_and_ctrl_c_cancels(cell_env: dict[str, str]) -> None:
    exe = str(Path(sys.executable).parent / "pack_order")
    done = subprocess.run(
        [exe, "apple", "lemon", "--order-id", "cli"],
        env=cell_env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "[1/2] #1 apple (soft)" in done.stdout and "[2/2] #2 lemon" in done.stdout, done.stdout
    assert "order 'cli' completed: 2/2 placed" in done.stdout and "report.md" in done.stdout

    proc = subprocess.Popen(
        [exe, "orange", "plum", "cracker_box", "pudding_box", "sugar_box", "--order-id", "cli_cancel"],
        env=cell_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    out = []
    assert proc.stdout is not None
    deadline = time.monotonic() + 300
    for line in proc.stdout:
        out.append(line)
        if line.startswith("[1/5]"):
            proc.send_signal(signal.SIGINT)
            break
        assert time.monotonic() < deadline, "".join(out)
    rest, _ = proc.communicate(timeout=120)
    text = "".join(out) + rest
    assert proc.returncode == 130, text
    assert "cancelling" in text and "order 'cli_cancel' cancelled:" in text, text

    missing = subprocess.run(
        [exe, "apple", "--wait", "2", "--namespace", "nobody_here"],
        env=cell_env,
        capture_output=True,
        text=True,
    )
    assert missing.returncode == 2 and "no cell serves /nobody_here/pack/packer/pack_order" in missing.stdout


def test_pack_cell_serve_keeps_the_cell_up_for_pack_order(cell_env: dict[str, str], tmp_path: Path) -> None:
    """`pack_cell --serve` (no start-up order) packs what pack_order sends and stops on Ctrl-C."""
    bindir = Path(sys.executable).parent
    cell = subprocess.Popen(
        [str(bindir / "pack_cell"), "--serve", "--report-dir", str(tmp_path / "served"), "--quiet"],
        env=cell_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        done = subprocess.run(
            [str(bindir / "pack_order"), "apple", "orange", "--order-id", "served", "--wait", "120"],
            env=cell_env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, done.stdout + done.stderr
        assert "order 'served' completed: 2/2 placed" in done.stdout, done.stdout
        assert (tmp_path / "served" / "served" / "report.md").is_file()
    finally:
        cell.send_signal(signal.SIGINT)
        out, _ = cell.communicate(timeout=60)
    assert cell.returncode == 0, out
    assert "serving orders on /pack/packer/pack_order" in out and "pack_cell: stopped" in out, out
