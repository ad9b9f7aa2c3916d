"""Fault cases of the cell, over DDS between separate processes on an isolated domain: what a careless
or hostile integrator does, and what the cell must do about it (issue: reliability), over the typed
interfaces of issue 35 (PackOrder goals, the simulator's services, typed result topics)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from cell_helpers import affordance_node_with_item

from pack_msgs_py import (
    PACK_ITEM_RESULT_TOPIC,
    PACK_RESULT_TOPIC,
    SCENE_STATE_TOPIC,
    OrderResult,
    PackedItem,
    SceneState,
    cloud_to_msg,
    latched_qos,
)
from pack_msgs_py.node_support import DIAGNOSTICS_TOPIC
from pack_msgs_py.typed_msgs import to_msg

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

ROOT = Path(__file__).resolve().parents[1]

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
    states = {
        ns: listener.collect_payloads(SceneState, f"/{ns}/{SCENE_STATE_TOPIC}", latched_qos())
        for ns in ("a", "b")
    }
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
        last = states[ns][-1]
        assert sorted(i.name for i in last.items) == sorted(order.split(",")), (ns, last.items)


def _reliable() -> Any:
    from pack_msgs_py import command_qos

    return command_qos()


def _scene(n: int = 4000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(-0.19, 0.19, (n, 2)), np.zeros(n)]).astype(np.float32)
    return xyz, rng.integers(0, 256, (n, 3), dtype=np.uint8)


def _diagnostics(listener: Listener) -> list:
    from diagnostic_msgs.msg import DiagnosticArray

    return listener.collect(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)


def test_affordance_node_answers_after_every_kind_of_bad_scene_cloud(cell: Cell, listener: Listener) -> None:
    """Finding 1: each skip reason after a normal item, then a good pair: the node still answers,
    and /diagnostics shows the last problem while the heartbeat goes on."""
    diagnostics = _diagnostics(listener)
    node, scene_pub, predictions = affordance_node_with_item(cell, listener)
    now = listener.main.get_clock().now
    xyz, rgb = _scene()
    mostly_nan = xyz.copy()
    mostly_nan[: int(0.8 * len(xyz))] = np.nan
    far = xyz * 1e9
    same = np.repeat(xyz[:1], len(xyz), axis=0)
    bad = {
        "NaN or infinite": cloud_to_msg(mostly_nan, rgb, stamp=now()),
        "is empty": cloud_to_msg(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), stamp=now()),
        "expected 'box'": cloud_to_msg(xyz, rgb, frame_id="camera_link", stamp=now()),
        "in frame ''": cloud_to_msg(xyz, rgb, frame_id="", stamp=now()),
        "outside the": cloud_to_msg(far, rgb, stamp=now()),
        "all the same": cloud_to_msg(same, rgb, stamp=now()),
    }
    for k, (reason, msg) in enumerate(bad.items()):
        scene_pub.publish(cloud_to_msg(*_scene(seed=k + 1)))  # a normal scene first: a prediction
        assert listener.spin_until(lambda n=k + 1: len(predictions) >= n, 60.0), cell.log(node)
        scene_pub.publish(msg)
        assert listener.spin_until(lambda r=reason: r in cell.log(node), 20.0), (reason, cell.log(node))
    # Two different unstamped clouds of the same size: both scored (deduplicated by content).
    before = len(predictions)
    for seed in (20, 21):
        a, b = _scene(seed=seed)
        msg = cloud_to_msg(a, b)  # stamp 0
        scene_pub.publish(msg)
        assert listener.spin_until(lambda n=before + 1: len(predictions) >= n, 60.0), cell.log(node)
        before = len(predictions)
    assert node.proc is not None and node.proc.poll() is None
    assert "Traceback" not in cell.log(node) and "severity" not in cell.log(node)

    def statuses() -> list:
        return [s for m in diagnostics for s in m.status if s.name == "/affordance_node"]

    assert listener.spin_until(lambda: len(statuses()) >= 3, 15.0), len(statuses())  # 1 Hz heartbeat
    ours = statuses()
    assert ours[-1].level in (b"\x00", b"\x01")  # OK or WARN: working, never ERROR
    beats = [int(next(v.value for v in s.values if v.key == "heartbeat")) for s in ours]
    assert beats == sorted(beats) and beats[-1] >= 3
    assert any("pair skipped" in s.message for s in ours)
    assert node.stop() == 0, cell.log(node)[-4000:]  # the log holds a crash's stacks (faulthandler)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl_c", "sigterm"])
def test_a_signal_while_the_node_scores_stops_it_cleanly(cell: Cell, listener: Listener, signum: int) -> None:
    """Ctrl-C (a terminal, ``NodeProcess.stop``) or SIGTERM (a supervisor, systemd, docker stop) just
    after a scene arrives, with the worker scoring and the heartbeat publishing: the node takes
    itself down in order (run_node) and exits 0 without a traceback, and quickly."""
    node, scene_pub, predictions = affordance_node_with_item(cell, listener)
    now = listener.main.get_clock().now
    scene_pub.publish(cloud_to_msg(*_scene(seed=1), stamp=now()))
    assert listener.spin_until(lambda: len(predictions) >= 1, 60.0), cell.log(node)  # it is serving
    scene_pub.publish(cloud_to_msg(*_scene(n=10000, seed=2), stamp=now()))
    time.sleep(0.05)  # delivered; the worker scores it for longer than this (a 10k-point scene)
    assert node.proc is not None
    t = time.monotonic()
    node.proc.send_signal(signum)
    status = node.proc.wait(timeout=20.0)
    log = cell.log(node)
    assert status == 0 and "Traceback" not in log and "Fatal Python error" not in log, log[-4000:]
    assert time.monotonic() - t < 15.0, log[-2000:]


def _small_box_config(tmp_path: Path) -> Path:
    text = (ROOT / "packages/pack_cell/pack_cell/config/cell.yaml").read_text()
    assert "box: {}" in text
    text = text.replace("box: {}", "box: {inner_z: 0.06}")  # one layer of cracker boxes
    path = tmp_path / "small_box.yaml"
    path.write_text(text)
    return path


def _run_bringup(args: list[str], env: dict[str, str], timeout: float = 400) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "pack_cell.bringup", "--quiet", "--timeout", str(timeout), *args]
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout + 60)


def test_a_full_box_ends_the_order_incomplete_and_nothing_rests_outside(
    tmp_path: Path, cell_env: dict[str, str], listener: Listener
) -> None:
    """Finding 3: a 0.4 x 0.4 x 0.06 m box takes one layer of cracker boxes (a box on a box stands
    above the rim); once no candidate leaves one inside, the rest of the order is not packed and
    the order is incomplete, and nothing rests outside the box."""
    states = listener.collect_payloads(SceneState, SCENE_STATE_TOPIC, latched_qos())
    config = _small_box_config(tmp_path)
    proc = subprocess.Popen(
        [sys.executable, "-m", "pack_cell.bringup", "--quiet", "--config", str(config)]
        + ["--order", ",".join(["cracker_box"] * 8), "--order-id", "full", "--report-dir", str(tmp_path)],
        env=cell_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + 400
    while proc.poll() is None and time.monotonic() < deadline:
        listener.executor.spin_once(timeout_sec=0.1)
    out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 2, out[-3000:]  # not every item placed
    report = json.loads((tmp_path / "full" / "results.json").read_text())
    errors = [i["error"] for i in report["items"]]
    assert any(e.startswith("box full") for e in errors), errors
    first_full = next(k for k, e in enumerate(errors) if e.startswith("box full"))
    assert all(e == "not packed: the box is full" for e in errors[first_full + 1 :]), errors
    assert report["meta"]["stopped"] == "the box is full"
    assert "box full" in (tmp_path / "full" / "report.md").read_text()
    from pack_msgs_py.box import BoxSpec
    from pack_sim.geometry import outside_reason

    box = BoxSpec(0.4, 0.4, 0.06)
    last = states[-1]
    assert last.items and all(outside_reason(box, i.position, i.size[2]) is None for i in last.items)
    # A reset whose items cannot fit is refused, and so is the order that needed it.
    res = _run_bringup(
        ["--config", str(config), "--scene-items", ",".join(["cracker_box"] * 9), "--order", "apple"]
        + ["--order-id", "nofit", "--report-dir", str(tmp_path / "nofit")],
        cell_env,
    )
    assert res.returncode != 0
    assert "do not fit in the box" in res.stdout + res.stderr, res.stdout[-2000:] + res.stderr[-2000:]


def test_a_killed_packer_loses_nothing_and_a_restarted_one_resumes(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """Finding 4: SIGKILL after the first item: its result is in the journal and the report, no
    temporary file is left in the report folder; a new packer with the same order resumes it; the
    order id cannot be used again, nor a path as an order id."""
    from pack_cell.order_journal import OrderJournal

    items = listener.collect_payloads(PackedItem, PACK_ITEM_RESULT_TOPIC, _reliable())
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    reports = tmp_path / "reports"
    order = ["sugar_box", "apple", "chips_can"]
    cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    packer = cell.start("pack_cell.packer_node", order=order, order_id="o1", report_dir=str(reports))
    assert listener.spin_until(lambda: bool(items), 180.0), cell.log(packer)
    assert packer.proc is not None
    packer.proc.send_signal(signal.SIGKILL)
    packer.proc.wait(timeout=10)
    folder = reports / "o1"
    journal = OrderJournal(folder).read()
    assert not journal.finished and len(journal.items) >= 1 and journal.items[0].item == "sugar_box"
    saved = json.loads((folder / "results.json").read_text())
    assert [i["item"] for i in saved["items"]] == [i.item for i in journal.items]
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]  # no temporary files

    again = cell.start(
        "pack_cell.packer_node", name="packer_again", order=order, order_id="o1", report_dir=str(reports)
    )
    assert listener.spin_until(lambda: bool(results), 180.0), cell.log(again)
    result = results[-1]
    assert result.completed and [i.item for i in result.items] == order, cell.log(again)
    assert "resuming after item" in cell.log(again)
    assert OrderJournal(folder).read().finished
    first_placed = journal.items[0]
    assert result.items[0].to_dict() == first_placed.to_dict()  # the journalled item, not packed twice

    for order_id, reason in (("o1", "was used before"), ("..", "plain name"), ("a/b", "plain name")):
        refused, status = listener.order(["apple"], order_id).result(60.0)
        assert refused.order_id == order_id and status == GoalStatus.STATUS_ABORTED, (refused, status)
        assert not refused.completed and not refused.items and reason in refused.error, refused
    assert not (reports.parent / "results.json").exists()
    assert OrderJournal(folder).read().finished and not (reports / "a").exists()


def test_every_command_gets_an_answer(cell: Cell, listener: Listener) -> None:
    """Finding 5: a burst of 40 placement requests (sent at once, none awaited) gets 40 answers,
    each on the result topic too; a malformed request (no item, a NaN coordinate) gets an error
    answer under its request id naming the field; a malformed reset (an empty item name) gets the
    unchanged state with an error naming the field, on the state topic too (issue 35: the
    simulator's services; the String topics' JSON-only faults, a missing field or a seed "x", have
    no typed form)."""
    import math

    from pack_interfaces.srv import Place, Reset

    from pack_msgs_py import (
        PLACE_RESULT_TOPIC,
        PLACE_SERVICE,
        RESET_SERVICE,
        PlacementCommand,
        PlacementResult,
    )

    answers = listener.collect_payloads(PlacementResult, PLACE_RESULT_TOPIC, _reliable())
    states = listener.collect_payloads(SceneState, SCENE_STATE_TOPIC, latched_qos())
    sim = cell.start("pack_sim.sim_node")
    place = listener.main.create_client(Place, PLACE_SERVICE)
    assert listener.spin_until(lambda: bool(states) and place.service_is_ready(), 180.0), cell.log(sim)
    assert listener.spin_until(lambda: "ready in" in cell.log(sim), 30.0), cell.log(sim)
    rng = np.random.default_rng(3)
    futures = {}
    for k in range(40):
        x, y = rng.uniform(-0.15, 0.15, 2)
        command = PlacementCommand(item="apple", x=x, y=y, request_id=f"burst{k}", keep_if_unstable=False)
        futures[command.request_id] = place.call_async(to_msg(command))
    futures["bad1"] = place.call_async(Place.Request(item="", x=math.nan, request_id="bad1"))
    assert listener.spin_until(lambda: all(f.done() for f in futures.values()), 300.0), (
        sum(f.done() for f in futures.values()),
        cell.log(sim)[-2000:],
    )
    got = {rid: f.result().result for rid, f in futures.items()}
    assert all(r.request_id == rid for rid, r in got.items()), [(rid, r.request_id) for rid, r in got.items()]
    assert all(not got[f"burst{k}"].error for k in range(40)), [got[f"burst{k}"].error for k in range(40)]
    bad = got["bad1"]
    assert bad.error.startswith("placement command rejected: ") and not bad.kept, bad.error
    assert "placement_command.item: expected a non-empty string" in bad.error, bad.error
    assert listener.spin_until(lambda: len(answers) >= 41, 30.0), len(answers)  # observers see each
    assert sorted(r.request_id for r in answers) == sorted(futures), sorted(r.request_id for r in answers)

    kept = sum(r.kept for r in got.values())  # each apple that stayed is in the box, nothing else
    assert listener.spin_until(lambda: len(states[-1].items) == kept, 30.0), (kept, states[-1].items)
    before = states[-1]
    answer = listener.call(Reset, RESET_SERVICE, Reset.Request(items=["apple", ""], request_id="r9"), 60.0)
    error = answer.state.error
    assert answer.state.request_id == "r9" and error.startswith("reset rejected"), error
    assert "reset_request.items[1]: expected a non-empty string" in error, error
    assert sorted(i.name for i in answer.state.items) == sorted(i.name for i in before.items)  # unchanged
    assert listener.spin_until(lambda: states[-1].request_id == "r9", 30.0)
    assert states[-1].error == error
    assert sim.proc is not None and sim.proc.poll() is None


def test_a_restarted_sim_fails_the_order_clearly(cell: Cell, listener: Listener, tmp_path: Path) -> None:
    """Finding 6: the sim is killed and restarted mid-order: the packer sees the new generation and
    reports the rest of the order as not packed, instead of packing into the new, empty box."""
    items = listener.collect_payloads(PackedItem, PACK_ITEM_RESULT_TOPIC, _reliable())
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    sim = cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    packer = cell.start(
        "pack_cell.packer_node",
        order=["sugar_box", "apple", "chips_can", "orange"],
        order_id="restart",
        report_dir=str(tmp_path),
        place_timeout_s=20.0,
        prediction_timeout_s=10.0,
        present_timeout_s=20.0,  # a present sent to the killed sim is not answered
    )
    assert listener.spin_until(lambda: bool(items), 180.0), cell.log(packer)
    assert sim.proc is not None
    sim.proc.send_signal(signal.SIGKILL)
    sim.proc.wait(timeout=10)
    cell.start("pack_sim.sim_node", name="sim_restarted")
    assert listener.spin_until(lambda: bool(results), 240.0), cell.log(packer)
    result = results[-1]
    assert not result.completed and "simulator restarted" in result.error, result
    assert result.items[0].placed
    assert any("simulator restarted" in i.error for i in result.items[1:]), [i.error for i in result.items]


def test_items_the_simulator_cannot_take_fail_and_the_order_still_ends(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """A scene state, then no simulator to present the items to (sim_node gone, or still coming
    back up): each item fails with the reason and the order ends with a result that lists every
    item and a report on disk (it used to abort with no items, though the journal held them)."""
    from pack_interfaces.msg import SceneState as SceneStateMsg

    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    state_pub = listener.main.create_publisher(SceneStateMsg, SCENE_STATE_TOPIC, latched_qos())
    stamp = listener.main.get_clock().now().nanoseconds * 1e-9
    state_pub.publish(to_msg(SceneState(items=(), seed=None, stamp=stamp, generation="gone")))
    packer = cell.start(
        "pack_cell.packer_node",
        order=["apple", "orange"],
        order_id="no_sim",
        report_dir=str(tmp_path),
        reset_before_order=False,
    )
    assert listener.spin_until(lambda: bool(results), 120.0), cell.log(packer)
    result = results[-1]
    assert not result.completed and [i.item for i in result.items] == ["apple", "orange"], result
    assert all("pack/sim/present service (is sim_node running?)" in i.error for i in result.items), result
    report = json.loads((Path(result.report_dir) / "results.json").read_text())
    assert [i["item"] for i in report["items"]] == ["apple", "orange"]
    assert packer.stop() == 0, cell.log(packer)[-4000:]


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, p in parents.items() if p in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.parametrize("when", ["starting", "working"])
def test_a_killed_generate_data_leaves_no_process_behind(tmp_path: Path, when: str) -> None:
    """Finding 7: SIGKILL of generate_data --workers 2 mid-run: its workers, the manager and the
    resource tracker all end within seconds instead of running on. ``starting``: killed as soon as
    its workers exist, while they still import torch and SAPIEN (they once stayed behind for good,
    having taken init for their parent); ``working``: once the first shard is written."""
    exe = Path(sys.executable).parent / "generate_data"
    argv = [str(exe), "--labels", "semantic", "--scenes", "40", "--trials", "4", "--workers", "2"]
    argv += ["--shard-size", "2", "--points", "2000", "--item-points", "1000", "--no-progress"]
    data = tmp_path / "data"
    proc = subprocess.Popen(argv + ["--out", str(data)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    children: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(children) < 3 and proc.poll() is None:
            time.sleep(0.2)
            children = _children(proc.pid)
        assert len(children) >= 3, ("workers did not start", proc.poll())
        while when == "working" and time.monotonic() < deadline and not list(data.glob("shard_*.npz")):
            time.sleep(0.2)
        children = _children(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        # A starting worker ends once its imports are done: allow for a loaded machine.
        deadline = time.monotonic() + (60 if when == "starting" else 15)
        while time.monotonic() < deadline and any(_alive(c) for c in children):
            time.sleep(0.5)
        assert not [c for c in children if _alive(c)], "processes left behind"
    finally:  # even if the test fails: the children it saw (reparented once the parent died)
        for c in children | _children(proc.pid) | {proc.pid}:
            try:
                os.kill(c, signal.SIGKILL)
            except OSError:
                pass


def test_bad_packer_parameters_are_refused_with_a_reason(cell: Cell, listener: Listener) -> None:
    """Finding 8: retries:=-1 stops the packer at start-up with one clear line (no AssertionError);
    one-class training data: test_affordance_cli; clouds far outside the box or of identical
    points: the bad-scene-cloud test above."""
    packer = cell.start("pack_cell.packer_node", retries=-1)
    assert packer.proc is not None and packer.proc.wait(timeout=60) == 1
    log = cell.log(packer)
    assert "retries out of range. Min: 0" in log and "Traceback" not in log and "AssertionError" not in log


def test_an_order_cut_short_by_an_error_lists_what_it_had_packed(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """An unexpected error mid-order (here its report folder replaced by a file, as a clean-up
    script or a full disk would): the order result lists the items already in the box and says
    why it stopped; it used to come back with no items. The packer serves the next order."""
    import shutil

    items = listener.collect_payloads(PackedItem, PACK_ITEM_RESULT_TOPIC, _reliable())
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    packer = cell.start(
        "pack_cell.packer_node",
        order=["sugar_box", "apple", "chips_can", "orange"],
        order_id="cut_short",
        report_dir=str(tmp_path),
        heatmap_png=False,
    )
    assert listener.spin_until(lambda: bool(items), 180.0), cell.log(packer)
    folder = tmp_path / "cut_short"
    shutil.rmtree(folder)
    folder.write_text("not a folder")
    assert listener.spin_until(lambda: bool(results), 120.0), cell.log(packer)
    result = results[-1]
    assert not result.completed and result.error.startswith("aborted after "), result.error
    assert "NotADirectoryError" in result.error and result.report_dir == "", result
    assert 1 <= len(result.items) < 4 and result.items[0].item == "sugar_box" and result.items[0].placed
    following = listener.order(["peach"], "next")
    answer, status = following.result(120.0)
    assert answer.order_id == "next" and answer.items[0].item == "peach", cell.log(packer)
    assert status == (GoalStatus.STATUS_SUCCEEDED if answer.completed else GoalStatus.STATUS_ABORTED)
    listener.spin_until(lambda: bool(following.feedback), 10.0)  # a topic: it may trail the result
    assert [i.item for i in following.feedback] == ["peach"] and following.progress == [(1, 1)]
    assert listener.spin_until(lambda: results[-1].order_id == "next", 30.0)  # and on the topic
    assert packer.stop() == 0, cell.log(packer)[-4000:]
