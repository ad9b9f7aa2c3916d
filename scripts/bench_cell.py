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

Figures, not a timed test.    .venv/bin/python scripts/bench_cell.py [--order a,b,c] [--repeat 2]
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

from bench_foundation import machine

from pack_cell.config import load_cell_config

STAGES = ("present_s", "predict_s", "place_s", "sense_s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--order", default=",".join(load_cell_config().thesis_order))
    ap.add_argument("--repeat", type=int, default=2, help="orders packed (fresh cell each)")
    ap.add_argument("--checkpoint", default="developed")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    rows: list[dict] = []
    walls = []
    for r in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            cmd = [sys.executable, "-m", "pack_cell.bringup", "--order", args.order, "--order-id", "bench",
                   "--report-dir", tmp, "--seed", str(r), "--checkpoint", args.checkpoint, "--quiet",
                   "--domain-id", str(30 + os.getpid() % 60)]  # fmt: skip
            res = subprocess.run(cmd, capture_output=True, text=True)
            walls.append(time.perf_counter() - t)
            if res.returncode not in (0, 2):
                sys.exit(f"pack_cell failed ({res.returncode}):\n{res.stdout}\n{res.stderr}")
            rows += [
                i for i in json.loads((Path(tmp) / "bench/results.json").read_text())["items"] if i["placed"]
            ]
    n = len(rows)
    print(
        f"{n} items placed in {args.repeat} order(s) of {len(args.order.split(','))}, {args.checkpoint} model"
    )
    print(f"bring-up + order wall time: {', '.join(f'{w:.1f} s' for w in walls)} (includes node start-up)")
    print(f"{'stage':10s} {'median':>8s} {'mean':>8s} {'min':>8s} {'max':>8s}   (ms per item)")
    for name in (*STAGES, "overhead_s", "total_s"):
        if name == "overhead_s":
            values = [i["total_s"] - sum(i[s] for s in STAGES) for i in rows]
        else:
            values = [i[name] for i in rows]
        print(
            f"{name[:-2]:10s} {1000 * statistics.median(values):8.0f} {1000 * statistics.mean(values):8.0f} "
            f"{1000 * min(values):8.0f} {1000 * max(values):8.0f}"
        )


if __name__ == "__main__":
    main()
