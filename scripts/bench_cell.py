#!/usr/bin/env python3
"""Benchmark of the whole packing loop over DDS: per-item latency and where it goes.

Brings the cell up with pack_cell (sim_node, affordance_node, packer_node as separate processes
on an isolated domain), packs an order into an empty box, and breaks each item's time down from
the packer's results (the nodes measure their own parts):

    present   request -> item cloud published -> prediction received, less the network's time
    predict   the network on the (scene, item) pair, in the affordance node
    place     the simulated drop and settling (all attempts), in the sim node
    sense     rendering and publishing the new scene cloud after the placement, in the sim node
    overhead  the rest: DDS transport, JSON, the packer's waits and judgement
    total     request to judged result

With --budgets, the same orders run under each thread budget in turn (interleaved, a fresh cell
each): RxT gives sim_node R render threads (render_threads) and affordance_node T torch threads
(threads); 0 = the library's default (as many as cores). The stages run one after another, so a
budget decides how many cores each stage may use and how the processes' idle threads get in each
other's way.

Figures, not a timed test.
    .venv/bin/python scripts/bench_cell.py [--order a,b,c] [--repeat 2]
    .venv/bin/python scripts/bench_cell.py --budgets 0x0,1x0,0x1,1x1 --repeat 2
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from bench_foundation import machine

from pack_cell.config import default_config_path, load_cell_config

STAGES = ("present_s", "predict_s", "place_s", "sense_s")


def budget_config(budget: str, folder: str) -> str:
    """A copy of the shipped cell config with render threads x torch threads set ('' = as shipped)."""
    if not budget:
        return ""
    render, torch_threads = (int(v) for v in budget.lower().split("x"))
    data = yaml.safe_load(default_config_path().read_text())
    data["nodes"]["sim_node"] = {**(data["nodes"].get("sim_node") or {}), "render_threads": render}
    data["nodes"]["affordance_node"] = {**data["nodes"]["affordance_node"], "threads": torch_threads}
    path = Path(folder) / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def pack(order: str, seed: int, checkpoint: str, budget: str) -> tuple[list[dict], float]:
    """Bring a fresh cell up, pack the order; (placed items' results, wall seconds)."""
    with tempfile.TemporaryDirectory() as tmp:
        config = budget_config(budget, tmp)
        t = time.perf_counter()
        cmd = [sys.executable, "-m", "pack_cell.bringup", "--order", order, "--order-id", "bench",
               "--report-dir", tmp, "--seed", str(seed), "--checkpoint", checkpoint, "--quiet",
               "--domain-id", str(30 + os.getpid() % 60)]  # fmt: skip
        cmd += ["--config", config] if config else []
        res = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t
        if res.returncode not in (0, 2):
            sys.exit(f"pack_cell failed ({res.returncode}):\n{res.stdout}\n{res.stderr}")
        items = json.loads((Path(tmp) / "bench/results.json").read_text())["items"]
    return [i for i in items if i["placed"]], wall


def stage_values(rows: list[dict], name: str) -> list[float]:
    if name == "overhead_s":
        return [i["total_s"] - sum(i[s] for s in STAGES) for i in rows]
    return [i[name] for i in rows]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--order", default=",".join(load_cell_config().thesis_order))
    ap.add_argument("--repeat", type=int, default=2, help="orders packed (fresh cell each)")
    ap.add_argument("--checkpoint", default="developed")
    ap.add_argument("--budgets", default="", help="comma-separated RxT thread budgets to compare")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    budgets = args.budgets.split(",") if args.budgets else [""]
    rows: dict[str, list[dict]] = {b: [] for b in budgets}
    walls: dict[str, list[float]] = {b: [] for b in budgets}
    for r in range(args.repeat):
        for b in budgets:  # interleaved, so drift in the machine's load hits every budget alike
            placed, wall = pack(args.order, r, args.checkpoint, b)
            rows[b] += placed
            walls[b].append(wall)
    n_items = len(args.order.split(","))
    for b in budgets:
        label = f"budget {b} (render threads x torch threads)" if b else "shipped thread settings"
        print(f"\n{label}: {len(rows[b])} items placed in {args.repeat} order(s) of {n_items}, "
              f"{args.checkpoint} model")  # fmt: skip
        times = ", ".join(f"{w:.1f} s" for w in walls[b])
        print(f"bring-up + order wall time: {times} (includes node start-up)")
        print(f"{'stage':10s} {'median':>8s} {'mean':>8s} {'min':>8s} {'max':>8s}   (ms per item)")
        for name in (*STAGES, "overhead_s", "total_s"):
            ms = [1000 * v for v in stage_values(rows[b], name)]
            print(
                f"{name[:-2]:10s} {statistics.median(ms):8.0f} {statistics.mean(ms):8.0f} "
                f"{min(ms):8.0f} {max(ms):8.0f}"
            )


if __name__ == "__main__":
    main()
