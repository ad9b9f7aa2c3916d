#!/usr/bin/env python3
"""Benchmark of the whole packing loop over DDS: per-item latency and where it goes.

Brings the cell up with pack_cell (sim_node, affordance_node, packer_node as separate processes
on an isolated domain), packs an order into an empty box, and breaks each item's time down from
the packer's results (the nodes measure their own parts):

    present   request -> item cloud published -> prediction received, less the network's time
    predict   the network on the (scene, item) pair, in the affordance node
    place     the simulated drop and settling (all attempts), in the sim node
    sense     rendering and publishing the new scene cloud after the placement, in the sim node
    verify    building the box's twin and checking candidates in it, in the packer (verify on)
    overhead  the rest: DDS transport and service calls, the packer's waits and judgement
    total     request to judged result

With --budgets, the same orders run under each thread budget in turn (interleaved, a fresh cell
each): RxT gives sim_node R render threads (render_threads) and affordance_node T torch threads
(threads); 0 = the library's default (as many as cores). The stages run one after another, so a
budget decides how many cores each stage may use and how the processes' idle threads get in each
other's way.

With --box-turns 1,2 the same for the affordance node's `box_turns` settings (the symmetry
average), each budget with each setting.

Figures, not a timed test.
    .venv/bin/python scripts/bench_cell.py [--order a,b,c] [--repeat 2]
    .venv/bin/python scripts/bench_cell.py --budgets 0x0,1x0,0x1,1x1 --repeat 2
    .venv/bin/python scripts/bench_cell.py --box-turns 1,2 --repeat 2
    .venv/bin/python scripts/bench_cell.py --verify on,off --repeat 2   # the twin's cost per item

Each figure is per item; "checked" is the candidates the twin checked.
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

STAGES = ("present_s", "predict_s", "place_s", "sense_s", "verify_s")


def budget_config(budget: str, folder: str, box_turns: int = 1, verify: bool = True) -> str:
    """A copy of the shipped cell config with render threads x torch threads set (budget '' = as
    shipped), the affordance node's box_turns and the packer's verify ('' when all are as shipped)."""
    if not budget and box_turns == 1 and verify:
        return ""
    data = yaml.safe_load(default_config_path().read_text())
    if not verify:
        data["nodes"]["packer_node"] = {**(data["nodes"].get("packer_node") or {}), "verify": False}
    if budget:
        render, torch_threads = (int(v) for v in budget.lower().split("x"))
        data["nodes"]["sim_node"] = {**(data["nodes"].get("sim_node") or {}), "render_threads": render}
        data["nodes"]["affordance_node"] = {**data["nodes"]["affordance_node"], "threads": torch_threads}
    if box_turns != 1:
        data["nodes"]["affordance_node"] = {**data["nodes"]["affordance_node"], "box_turns": box_turns}
    path = Path(folder) / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def pack(
    order: str, seed: int, checkpoint: str, budget: str, box_turns: int = 1, verify: bool = True
) -> tuple[list[dict], float]:
    """Bring a fresh cell up, pack the order; (placed items' results, wall seconds)."""
    with tempfile.TemporaryDirectory() as tmp:
        config = budget_config(budget, tmp, box_turns, verify)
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
    ap.add_argument("--box-turns", default="1", help="comma-separated affordance_node box_turns to compare")
    ap.add_argument("--verify", default="on", help="comma-separated packer verify settings: on, off")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    budgets = args.budgets.split(",") if args.budgets else [""]
    verifies = [v.strip() == "on" for v in args.verify.split(",")]
    variants = [(b, int(t), v) for b in budgets for t in args.box_turns.split(",") for v in verifies]
    rows: dict[tuple[str, int, bool], list[dict]] = {v: [] for v in variants}
    walls: dict[tuple[str, int, bool], list[float]] = {v: [] for v in variants}
    for r in range(args.repeat):
        for v in variants:  # interleaved, so drift in the machine's load hits every variant alike
            placed, wall = pack(args.order, r, args.checkpoint, *v)
            rows[v] += placed
            walls[v].append(wall)
    n_items = len(args.order.split(","))
    for key in variants:
        b, turns, verify = key
        label = f"budget {b} (render threads x torch threads)" if b else "shipped thread settings"
        label += f", box_turns {turns}" if turns != 1 else ""
        label += ", verify on (the twin)" if verify else ", verify off (algorithm 1)"
        print(f"\n{label}: {len(rows[key])} items placed in {args.repeat} order(s) of {n_items}, "
              f"{args.checkpoint} model")  # fmt: skip
        times = ", ".join(f"{w:.1f} s" for w in walls[key])
        print(f"bring-up + order wall time: {times} (includes node start-up)")
        print(f"{'stage':10s} {'median':>8s} {'mean':>8s} {'min':>8s} {'max':>8s}   (ms per item)")
        for name in (*STAGES, "overhead_s", "total_s"):
            ms = [1000 * v for v in stage_values(rows[key], name)]
            print(
                f"{name[:-2]:10s} {statistics.median(ms):8.0f} {statistics.mean(ms):8.0f} "
                f"{min(ms):8.0f} {max(ms):8.0f}"
            )
        checked = [i.get("checked", 0) for i in rows[key]]
        right = sum(i["stable"] and i["plausible"] for i in rows[key])
        print(f"checked    median {statistics.median(checked):.0f}, max {max(checked)}; "
              f"stable and plausible {right}/{len(rows[key])}")  # fmt: skip
        if verify:
            build = [1000 * i["twin_build_s"] for i in rows[key]]
            per_check = [
                1000 * (i["verify_s"] - i["twin_build_s"]) / i["checked"] for i in rows[key] if i["checked"]
            ]
            print(f"twin build median {statistics.median(build):.0f} ms (max {max(build):.0f}); one check "
                  f"median {statistics.median(per_check):.0f} ms (max {max(per_check):.0f})")  # fmt: skip


if __name__ == "__main__":
    main()
