"""pack_cell: bring the whole cell up from a venv (no ros2 launch needed) and pack one order.

Starts sim_node (or camera_node for the scene cloud), affordance_node and packer_node as separate
processes talking over DDS, exactly what the launch file starts in a ROS install, waits for the
packer to finish the order, then stops the other nodes with SIGINT (as Ctrl-C would). Each node's
output goes to <report-dir>/logs/<node>.log and, prefixed, to this terminal.

    pack_cell                                   # the thesis's 7-item order into an empty box
    pack_cell --order apple,lemon --report-dir out/cell
    pack_cell --checkpoint baseline --seed 3 --scene-items cracker_box,orange
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

THESIS_ORDER = ("sugar_box", "apple", "bleach_cleanser", "pudding_box", "chips_can", "peach", "orange")


@dataclass
class NodeProcess:
    """One node running as a child process, its output copied to a log file and the terminal."""

    name: str
    argv: list[str]
    log_path: Path
    echo: bool = True
    proc: subprocess.Popen | None = None
    _pump: threading.Thread | None = field(default=None, repr=False)

    def start(self, env: dict[str, str]) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen(
            self.argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
        )
        self._pump = threading.Thread(target=self._copy_output, daemon=True)
        self._pump.start()

    def _copy_output(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        with open(self.log_path, "w") as log:
            for line in self.proc.stdout:
                log.write(line)
                log.flush()
                if self.echo:
                    print(f"[{self.name}] {line}", end="", flush=True)

    def stop(self, grace_s: float = 10.0) -> int | None:
        """SIGINT (a clean shutdown), then SIGKILL after ``grace_s``; the exit status."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._pump is not None:
            self._pump.join(timeout=2.0)
        return self.proc.returncode


def _yaml_list(items: list[str]) -> str:
    return "[" + ", ".join(json.dumps(i) for i in items) + "]"


def write_params_file(path: Path, args: argparse.Namespace) -> Path:
    """One ROS 2 parameters file for the three nodes (keeps the command lines short and readable)."""
    order = [s for s in args.order.split(",") if s]
    scene = [s for s in args.scene_items.split(",") if s]
    report_dir = Path(args.report_dir).resolve()
    text = f"""# Written by pack_cell; the same parameters work with `ros2 run ... --ros-args --params-file`.
sim_node:
  ros__parameters:
    seed: {args.seed}
    scene_items: {_yaml_list(scene)}
affordance_node:
  ros__parameters:
    checkpoint: {json.dumps(args.checkpoint)}
    device: {json.dumps(args.device)}
packer_node:
  ros__parameters:
    order: {_yaml_list(order)}
    order_id: {json.dumps(args.order_id)}
    reset_before_order: true
    reset_seed: {args.seed}
    reset_items: {_yaml_list(scene)}
    report_dir: {json.dumps(str(report_dir))}
    retries: {args.retries}
    exit_when_done: true
"""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def node_command(module: str, params: Path) -> list[str]:
    return [sys.executable, "-u", "-m", module, "--ros-args", "--params-file", str(params)]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="pack_cell", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--order", default=",".join(THESIS_ORDER), help="comma-separated items (default: thesis order)"
    )
    ap.add_argument("--order-id", default="thesis_order", help="report subfolder name")
    ap.add_argument("--report-dir", default="pack_reports", help="folder for the report and the node logs")
    ap.add_argument("--checkpoint", default="developed", help="developed, baseline or a checkpoint path")
    ap.add_argument(
        "--scene-items", default="", help="comma-separated items already in the box (default: none)"
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the scene and of the cloud sampling")
    ap.add_argument("--retries", type=int, default=2, help="next-candidate retries after an unstable drop")
    ap.add_argument("--device", default="cpu", help="torch device of the affordance node")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: the environment's)")
    ap.add_argument("--timeout", type=float, default=900.0, help="give up after this many seconds")
    ap.add_argument("--quiet", action="store_true", help="only the packer's output on the terminal")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if not [s for s in args.order.split(",") if s]:
        print("pack_cell: --order is empty", file=sys.stderr)
        return 1
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", args.order_id):
        print(f"pack_cell: --order-id {args.order_id!r} may only use letters, digits, _ . -", file=sys.stderr)
        return 1
    report_dir = Path(args.report_dir)
    logs = report_dir / "logs"
    params = write_params_file(logs / "cell_params.yaml", args)
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    nodes = [
        NodeProcess("sim", node_command("pack_sim.sim_node", params), logs / "sim_node.log", not args.quiet),
        NodeProcess(
            "affordance",
            node_command("pack_affordance.affordance_node", params),
            logs / "affordance_node.log",
            not args.quiet,
        ),
    ]
    packer = NodeProcess(
        "packer", node_command("pack_affordance.packer_node", params), logs / "packer_node.log"
    )
    t0 = time.monotonic()
    status = 1
    try:
        for node in nodes + [packer]:
            node.start(env)
        deadline = t0 + args.timeout
        while packer.proc is not None and packer.proc.poll() is None:
            dead = [n.name for n in nodes if n.proc is not None and n.proc.poll() is not None]
            if dead:
                print(f"pack_cell: {', '.join(dead)} node exited early; see {logs}", file=sys.stderr)
                break
            if time.monotonic() > deadline:
                print(f"pack_cell: timed out after {args.timeout:.0f} s", file=sys.stderr)
                break
            time.sleep(0.2)
        status = _summarise(report_dir / args.order_id, time.monotonic() - t0)
    except KeyboardInterrupt:
        print("pack_cell: interrupted", file=sys.stderr)
    finally:
        for node in [packer] + nodes:
            node.stop()
    return status


def _summarise(folder: Path, seconds: float) -> int:
    """Print the order's outcome; 0 if every item was placed, 2 if not, 1 if there is no report."""
    results = folder / "results.json"
    if not results.is_file():
        print(f"pack_cell: no report in {folder}", file=sys.stderr)
        return 1
    data = json.loads(results.read_text())
    s = data["summary"]
    pct = lambda v: "n.a." if v is None else f"{100 * v:.0f} %"  # noqa: E731
    print(
        f"pack_cell: {s['placed']}/{s['items']} items placed in {seconds:.1f} s "
        f"(stable {pct(s['stable_rate'])}, plausible {pct(s['plausible_rate'])}, "
        f"MS < MD {pct(s['ms_lt_md_rate'])}); report: {folder / 'report.md'}"
    )
    return 0 if s["placed"] == s["items"] else 2


if __name__ == "__main__":
    raise SystemExit(main())
