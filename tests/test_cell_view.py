"""The cell's 3D view without ROS (issue 36, item 3): an order as a Rerun recording, read back with
Rerun's own reader (entities per step, the ``item`` timeline's steps = the order's items).

- the writer alone: a placed item, a failed one, the figures, the static box;
- over DDS: the packer with ``view_recording`` writes ``<report_dir>/<order_id>/cell.rrd`` holding
  one step per item, and streams the same order to a running viewer (``view_url``);
- ``pack_cell --view`` without a display serves the web viewer on localhost, prints its address,
  and what a client of that viewer receives holds the order; the page is the viewer's.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

from pack_cell.cell_view import (
    STEP_ENTITIES,
    VIEW_FILE,
    CellView,
    LiveViewer,
    free_path,
    open_command,
    recording_steps,
    rerun_binary,
    rerun_executable,
    viewer_env,
)
from pack_cell.placement_loop import failed_item
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.payloads import PlacementCandidate
from pack_sim.assets.item_library import ItemLibrary

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures
ROOT = Path(__file__).resolve().parents[1]
FIGURE = ROOT / "docs" / "figures" / "cell_packed_box.png"


def _placed(order_id: str, index: int, name: str, x: float, y: float):
    spec = ItemLibrary.from_files(None, None).spec(name)
    item = dataclasses.replace(
        failed_item(order_id, index, spec, "", 0.5),
        placed=True,
        x=x,
        y=y,
        z=0.0,
        score=0.8,
        stable=True,
        final_position=(x, y, 0.0),
    )
    return item, spec


def test_the_writer_logs_every_step_on_the_item_timeline(tmp_path: Path) -> None:
    apple, spec = _placed("w", 0, "apple", 0.1, 0.1)
    lemon = failed_item("w", 1, ItemLibrary.from_files(None, None).spec("lemon"), "box full: no place", 0.2)
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-0.2, 0.2, (2000, 3))
    rgb = rng.integers(0, 255, (2000, 3), dtype=np.uint8)
    candidates = [PlacementCandidate(x=0.1, y=0.1, z=0.0, yaw=0.0, score=0.9)] * 3
    path = tmp_path / "o" / VIEW_FILE
    view = CellView("w", BoxSpec(), path=path)
    view.step(
        apple,
        size=spec.size,
        colors=spec.colors,
        scene=(xyz, rgb),
        heatmap=(xyz, rng.uniform(0, 1, 2000)),
        candidates=candidates,
    )
    view.step(lemon)  # no prediction: its step is its text
    view.figure(0, FIGURE)
    view.figure(1, FIGURE, "figure/packed_box")
    view.close()

    steps = recording_steps(path)
    for entity in STEP_ENTITIES:
        assert steps[entity] == ([0, 1] if entity in ("step", "candidates/chosen") else [0]), (entity, steps)
    assert steps["items/00_apple"] == [0]  # placed items only; it stays on for later steps
    assert not any(e.startswith("items/01") for e in steps)
    assert steps["figure/step"] == [0] and steps["figure/packed_box"] == [1]
    assert steps["box/walls"] == [] and steps["box/floor"] == []  # static
    assert steps["metrics/seconds"] == [0, 1] and steps["metrics/score"] == [0]

    # a resumed order's second part gets its own file (same recording id: opened as one)
    assert free_path(path.parent) == path.parent / "cell.2.rrd"
    assert open_command(path, display=True) == f"{rerun_executable()} {path}"
    assert open_command(path, display=False) == f"{rerun_executable()} --web-viewer {path}"


def _received(
    viewer: LiveViewer, out: Path, want_steps: int, timeout_s: float = 60.0
) -> dict[str, list[int]]:
    """What a client of the running viewer receives (``rerun --connect URL --save FILE``), read back
    once it holds ``want_steps`` steps (or at the timeout)."""
    saver = subprocess.Popen(
        [rerun_binary(), "--connect", viewer.grpc_url, "--save", str(out)],
        env=viewer_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
    )
    steps: dict[str, list[int]] = {}
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            time.sleep(1.0)
            if out.is_file() and out.stat().st_size:
                try:
                    with warnings.catch_warnings():  # no footer yet: it is being written
                        warnings.simplefilter("ignore")
                        steps = recording_steps(out)
                except Exception:  # written as we read: try again
                    continue
                if len(steps.get("step", [])) >= want_steps:
                    break
    finally:
        saver.send_signal(signal.SIGINT)
        try:
            saver.wait(timeout=10)
        except subprocess.TimeoutExpired:
            saver.kill()
            saver.wait()
    return steps


@pytest.mark.dds
def test_an_order_over_dds_writes_its_recording_and_streams_it(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """The packer's view_recording and view_url: the order's file holds one step per item, each
    with the scene cloud, heatmap, candidates, the placed item and the report's step figure; a
    running viewer receives the same steps."""
    viewer = LiveViewer(web=True).start(tmp_path / "viewer.log")
    try:
        assert viewer.wait_ready(60.0), (tmp_path / "viewer.log").read_text()
        reports = tmp_path / "reports"
        cell.start("pack_sim.sim_node")
        cell.start("pack_affordance.affordance_node")
        packer = cell.start(
            "pack_cell.packer_node", report_dir=str(reports), view_recording=True, view_url=viewer.grpc_url
        )
        assert listener.spin_until(lambda: "ready" in cell.log(packer), 120.0), cell.log(packer)
        order = ["sugar_box", "apple", "orange"]
        result, _ = listener.order(order, order_id="viewed").result()
        assert result.completed and len(result.items) == len(order), result

        steps = recording_steps(reports / "viewed" / VIEW_FILE)
        every = list(range(len(order)))
        for entity in (*STEP_ENTITIES, "figure/step", "metrics/seconds"):
            assert steps[entity] == every, (entity, steps)
        for k, name in enumerate(order):
            assert steps[f"items/{k:02d}_{name}"] == [k]
        assert steps["figure/packed_box"] == [len(order) - 1]
        assert "3D view not" not in cell.log(packer) and "Traceback" not in cell.log(packer)

        live = _received(viewer, tmp_path / "received.rrd", len(order))
        for entity in (*STEP_ENTITIES, "figure/step"):
            assert live.get(entity) == every, (entity, live)
    finally:
        viewer.stop()


@pytest.mark.dds
def test_pack_cell_view_serves_the_web_viewer_without_a_display(
    cell_env: dict[str, str], tmp_path: Path
) -> None:
    env = {k: v for k, v in cell_env.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    argv = [str(Path(sys.executable).parent / "pack_cell"), "--view", "--order", "apple,lemon"]
    argv += ["--order-id", "live", "--report-dir", str(tmp_path / "reports"), "--quiet"]
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    try:
        assert proc.stdout is not None
        for line in proc.stdout:  # until the order is done and the viewer keeps serving it
            lines.append(line)
            if "Ctrl-C stops the viewer" in line or "pack_cell: " in line and "error" in line.lower():
                break
        text = "".join(lines)
        assert "pack_cell: 2/2 items placed" in text, text
        page = next(ln for ln in lines if "live 3D view: open " in ln).split("open ", 1)[1].strip()
        assert page.startswith("http://127.0.0.1:"), page
        with urllib.request.urlopen(page, timeout=10) as answer:  # the viewer's own page, on localhost
            assert answer.status == 200 and b"rerun" in answer.read().lower()
        grpc = urllib.parse.parse_qs(urllib.parse.urlparse(page).query)["url"][0]
        viewer = LiveViewer(web=True)
        viewer.grpc_url = grpc
        live = _received(viewer, tmp_path / "received.rrd", 2)
        assert live.get("step") == [0, 1] and live.get("scene/cloud") == [0, 1], live
        assert not (tmp_path / "reports" / "live" / VIEW_FILE).exists()  # streamed only: no file asked for
        proc.send_signal(signal.SIGINT)  # Ctrl-C: the viewer stops, the order's status stands
        assert proc.wait(timeout=30) == 0, text
        web_port = urllib.parse.urlparse(page).port
        with socket.socket() as s:  # the viewer itself is gone (no orphan left serving)
            assert s.connect_ex(("127.0.0.1", web_port)) != 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        assert proc.stdout is not None
        proc.stdout.close()
    assert os.environ.get("DISPLAY") == cell_env.get("DISPLAY")  # the test's own environment untouched


def test_the_evaluation_records_the_whole_orders_that_failed(tmp_path: Path) -> None:
    """``evaluate_affordance ... --record``: order_run writes a recording of an order that failed
    (the baseline model on the thesis order's first three items: one step per item, the model's
    heatmap and candidates, the scene rendered after each drop) and none of one that did not (the
    oracle)."""
    from pack_affordance.inference.predictor import AffordancePredictor
    from pack_affordance.network.checkpoint import resolve_checkpoint
    from pack_cell.config import load_cell_config
    from pack_cell.evaluation.experiments import Evaluation
    from pack_cell.evaluation.orders import order_run
    from pack_cell.evaluation.placers import ModelPlacer, OraclePlacer
    from pack_sim.packing_sim import PackingSim

    config = load_cell_config()
    sim = PackingSim(box=config.box)
    baseline = ModelPlacer(
        "baseline",
        AffordancePredictor(resolve_checkpoint("baseline"), threads=2),
        config.placement_settings(),
    )
    ev = Evaluation(sim, {"baseline": baseline}, {}, tmp_path, quick=True, record=tmp_path / "recordings")
    thesis = list(config.thesis_order)[:3]  # sugar box, apple, bleach cleanser: the baseline fails them
    failed = order_run(ev, baseline, thesis, 0)
    assert not failed["completed"], failed["success"]
    path = tmp_path / failed["recording"]
    assert path.parent == tmp_path / "recordings" / "baseline" and path.suffix == ".rrd"
    steps = recording_steps(path)
    every = list(range(len(thesis)))
    for entity in ("scene/cloud", "heatmap", "candidates", "step"):
        assert steps[entity] == every, (entity, steps)
    assert not list(path.parent.glob(".*.part"))  # staged, then moved under its name

    done = order_run(ev, OraclePlacer(), ["apple", "lemon"], 1)
    assert done["completed"] and "recording" not in done
    assert not (tmp_path / "recordings" / "oracle").exists() or not any(
        (tmp_path / "recordings" / "oracle").iterdir()
    )
