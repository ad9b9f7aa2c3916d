"""pack_cell: bring the whole cell up from a venv (no ros2 launch needed) and pack one order.

Starts the nodes that ``ros2 launch pack_cell pack_cell.launch.py`` starts in a ROS install (the
same plan, ``pack_cell.launch_plan``, from the same config file, config/cell.yaml): sim_node (and
camera_node for a camera scene source), affordance_node and packer_node, as separate processes
talking over DDS. It waits for the packer to finish the order, then stops the other nodes with
SIGINT (as Ctrl-C would). Each node's output goes to <report-dir>/logs/<node>.log and, prefixed,
to this terminal. Every launch argument is an option here (scene_source -> --scene-source).

    pack_cell                                   # the thesis's 7-item order into an empty box
    pack_cell --order apple,lemon --report-dir out/cell
    pack_cell --checkpoint baseline --seed 3 --scene-items cracker_box,orange
    pack_cell --scene-source realsense_bag --bag-path box.bag --order apple
    pack_cell --serve                           # no order: the cell waits for pack_order goals
    pack_cell --view                            # a live 3D view (Rerun; the web viewer without a display)
    pack_cell --view-recording                  # <report-dir>/<order-id>/cell.rrd: rerun cell.rrd opens it

Exit status: 0 every item of the order was placed (--serve: stopped with Ctrl-C); 2 some were not;
3 a node died before the order was done (the message names it and says how it ended); 1 no
report, a bad option, a timeout or an interrupt.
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
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pack_cell.cell_view import VIEW_FILE, LiveViewer, open_command
from pack_cell.config import CellConfig, CellConfigError, load_cell_config
from pack_cell.launch_plan import NodeLaunch, cell_nodes
from pack_msgs_py import PACK_ORDER_ACTION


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


NODE_DIED = 3
"""Exit status when a node ended before the order was done."""


def how_it_ended(code: int | None) -> str:
    """A process's exit status in words: a signal by name, else the status."""
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with status {code}"


def ended(nodes: Iterable[NodeProcess]) -> list[str]:
    """How each of ``nodes`` that has ended by itself ended, with its log's last lines (it is
    stopped first, so that its output reaches the log); [] while all run."""
    lines = []
    for n in nodes:
        if n.proc is not None and n.proc.poll() is not None:
            n.stop()
            lines.append(f"{n.name} node {how_it_ended(n.proc.returncode)}: {last_lines(n.log_path)}")
    return lines


def last_lines(path: Path, n: int = 3) -> str:
    """The end of a node's log, for saying why it stopped."""
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "(no log)"
    return " | ".join(lines[-n:]) or "(empty log)"


def nested(params: dict[str, Any]) -> dict[str, Any]:
    """Dotted parameter names (box.inner_x) as the nested mappings a ROS params file uses."""
    out: dict[str, Any] = {}
    for name, value in params.items():
        *groups, leaf = name.split(".")
        level = out
        for g in groups:
            level = level.setdefault(g, {})
        level[leaf] = value
    return out


class _NoAliasDumper(yaml.SafeDumper):
    """Writes a value shared by two nodes twice instead of as an anchor and an alias."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def write_params_file(path: Path, nodes: list[NodeLaunch]) -> Path:
    """One ROS 2 parameters file for the nodes (the same file works with ``ros2 run ... --params-file``)."""
    # "/**/name": the node in whatever namespace the cell runs in.
    doc = {f"/**/{n.name}": {"ros__parameters": nested(n.parameters)} for n in nodes}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    text = yaml.dump(doc, Dumper=_NoAliasDumper, sort_keys=False)  # rcl refuses YAML aliases
    tmp.write_text("# Written by pack_cell from the cell config.\n" + text)
    tmp.replace(path)
    return path


def node_command(node: NodeLaunch, params: Path) -> list[str]:
    argv = [sys.executable, "-u", "-m", node.module, "--ros-args", "--params-file", str(params)]
    for source, target in node.remappings:
        argv += ["-r", f"{source}:={target}"]
    if node.namespace:
        argv += ["-r", f"__ns:={node.namespace}"]
    return argv


def option(name: str) -> str:
    return "--" + name.replace("_", "-")


def parse_args(argv: list[str] | None = None) -> tuple[argparse.Namespace, CellConfig]:
    """The config's launch arguments as options, plus the bring-up's own."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config", default="")
    known, _ = pre.parse_known_args(argv)
    config = load_cell_config(known.config or None)
    ap = argparse.ArgumentParser(
        prog="pack_cell", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--config", default="", help="cell config file (default: the shipped config/cell.yaml)")
    for a in config.arguments.values():
        shown = ",".join(a.default) if isinstance(a.default, list) else a.default
        extra = " (comma-separated)" if isinstance(a.default, list) else ""
        flag = {"nargs": "?", "const": "true"} if isinstance(a.default, bool) else {}  # --record alone
        ap.add_argument(
            option(a.name), default=None, choices=a.choices, help=f"{a.description}{extra} [{shown}]", **flag
        )
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: the environment's)")
    ap.add_argument("--timeout", type=float, default=900.0, help="give up after this many seconds")
    ap.add_argument("--quiet", action="store_true", help="only the packer's output on the terminal")
    ap.add_argument(
        "--serve",
        action="store_true",
        help="no start-up order: keep the cell up for orders sent with pack_order (Ctrl-C stops it)",
    )
    ap.add_argument(
        "--view",
        action="store_true",
        help="watch the order live in 3D: the Rerun viewer's window, or without a display its web viewer"
        " on localhost (the address is printed; after the order it serves until Ctrl-C)",
    )
    return ap.parse_args(argv), config


def plan(args: argparse.Namespace, config: CellConfig) -> list[NodeLaunch]:
    """The launch plan for these options; the packer exits after the order (``--serve``: it has
    none and waits for goals), reports go to an absolute folder (the nodes may run elsewhere)."""
    given = {a: getattr(args, a) for a in config.arguments if getattr(args, a) is not None}
    nodes = cell_nodes(config, given)
    for n in nodes:
        if n.executable == "packer_node":
            n.parameters.update(
                exit_when_done=not args.serve, report_dir=str(Path(n.parameters["report_dir"]).resolve())
            )
            if args.serve:
                n.parameters["order"] = []
    return nodes


def unknown_item(order: list[str], catalogue_file: str) -> str | None:
    """The first item of the order the catalogue lacks, in words (None: all known), checked before
    any node starts: by name only, no mesh is prepared."""
    from pack_sim.assets.catalogue import get_item
    from pack_sim.assets.item_library import ItemLibrary

    try:
        catalogue = ItemLibrary.from_files(catalogue_file or None).catalogue
    except (OSError, ValueError) as exc:
        return f"--catalogue {catalogue_file}: {exc}"
    for k, name in enumerate(order):
        try:
            get_item(name, catalogue)
        except (KeyError, ValueError) as exc:  # UnknownItemError lists the known names
            return f"--order item {k + 1} ({name[:60]!r}): {exc}"
    return None


def main(argv: list[str] | None = None) -> int:
    try:
        args, config = parse_args(argv)
        nodes_plan = plan(args, config)
    except CellConfigError as exc:
        print(f"pack_cell: {exc}", file=sys.stderr)
        return 1
    packer_params = next(n for n in nodes_plan if n.executable == "packer_node").parameters
    viewer = None
    if args.view:
        viewer = start_viewer(Path(packer_params["report_dir"]) / "logs")
        if viewer is None:
            return 1
        packer_params["view_url"] = viewer.grpc_url
    try:
        if args.serve:
            return serve(args, nodes_plan, Path(packer_params["report_dir"]))
        status = pack(args, nodes_plan, packer_params)
        if viewer is not None and viewer.web and status != 1:
            keep_serving(viewer)
        return status
    finally:
        if viewer is not None and viewer.web:
            viewer.stop()  # (a viewer window stays open for the user to close)


def start_viewer(logs: Path) -> LiveViewer | None:
    """The live viewer of ``--view``, started and accepting data; None (with the reason) if not."""
    viewer = LiveViewer().start(logs / "viewer.log")
    if not viewer.wait_ready(60.0):
        viewer.stop()
        print(f"pack_cell: the Rerun viewer did not start (see {logs / 'viewer.log'})", file=sys.stderr)
        return None
    if viewer.web:
        print(f"pack_cell: live 3D view: open {viewer.web_url}", flush=True)
    else:
        print("pack_cell: live 3D view in the Rerun viewer's window", flush=True)
    return viewer


def keep_serving(viewer: LiveViewer) -> None:
    """After the order, the web viewer serves it until Ctrl-C (or until the viewer ends)."""
    print(f"pack_cell: the order stays at {viewer.web_url} (Ctrl-C stops the viewer)", flush=True)
    try:
        while viewer.proc is not None and viewer.proc.poll() is None:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass


def pack(args: argparse.Namespace, nodes_plan: list[NodeLaunch], packer_params: dict[str, Any]) -> int:
    """The start-up order: the nodes up, the order packed, the nodes stopped; the exit status."""
    if not packer_params["order"]:
        print("pack_cell: --order is empty", file=sys.stderr)
        return 1
    if problem := unknown_item(packer_params["order"], packer_params["catalogue"]):
        print(f"pack_cell: {problem}", file=sys.stderr)
        return 1
    order_id = packer_params["order_id"]
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", order_id) or order_id in (".", ".."):
        print(f"pack_cell: --order-id {order_id!r} may only use letters, digits, _ . -", file=sys.stderr)
        return 1
    report_dir = Path(packer_params["report_dir"])
    logs = report_dir / "logs"
    procs, env = _processes(args, nodes_plan, logs)
    packer = procs.pop("packer_node")
    nodes = list(procs.values())
    t0 = time.monotonic()
    status = 1
    died: list[str] = []  # how each node that ended before the order was done ended
    try:
        for node in nodes + [packer]:
            node.start(env)
        deadline = t0 + args.timeout
        timed_out = False
        while packer.proc is not None and packer.proc.poll() is None:
            if died := ended(nodes):
                break
            if time.monotonic() > deadline:
                print(f"pack_cell: timed out after {args.timeout:.0f} s", file=sys.stderr)
                timed_out = True
                break
            time.sleep(0.2)
        code = packer.proc.poll() if packer.proc is not None else None
        if code not in (None, 0):
            packer.stop()
            died.append(f"packer node {how_it_ended(code)}: {last_lines(packer.log_path)}")
        status = _summarise(report_dir / order_id, time.monotonic() - t0, len(packer_params["order"]))
        if views := sorted((report_dir / order_id).glob(VIEW_FILE.replace(".", "*."))):
            print(f"pack_cell: 3D view of the order: {open_command(' '.join(map(str, views)))}")
        for line in died:
            print(f"pack_cell: {line}", file=sys.stderr)
        if died:
            print(f"pack_cell: node logs in {logs}", file=sys.stderr)
            status = NODE_DIED
        elif timed_out:
            status = 1
    except KeyboardInterrupt:
        print("pack_cell: interrupted", file=sys.stderr)
    finally:
        for node in [packer] + nodes:
            node.stop()
    return status


def _processes(
    args: argparse.Namespace, nodes_plan: list[NodeLaunch], logs: Path
) -> tuple[dict[str, NodeProcess], dict[str, str]]:
    """The nodes' processes (not started yet), by executable, and their environment."""
    params = write_params_file(logs / "cell_params.yaml", nodes_plan)
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    procs = {
        n.executable: NodeProcess(
            n.executable.removesuffix("_node"),
            node_command(n, params),
            logs / f"{n.executable}.log",
            echo=not args.quiet or n.executable == "packer_node",
        )
        for n in nodes_plan
    }
    return procs, env


def serve(args: argparse.Namespace, nodes_plan: list[NodeLaunch], report_dir: Path) -> int:
    """Keep the cell up for orders sent as PackOrder goals until Ctrl-C (status 0) or until a node
    ends by itself (NODE_DIED, naming it)."""
    logs = report_dir / "logs"
    procs, env = _processes(args, nodes_plan, logs)
    namespace = next(n.namespace for n in nodes_plan if n.executable == "packer_node")
    action = "/" + "/".join(s for s in (namespace.strip("/"), PACK_ORDER_ACTION) if s)
    status = 0
    try:
        for node in procs.values():
            node.start(env)
        print(f"pack_cell: serving orders on {action} (pack_order apple lemon ...; Ctrl-C stops the cell)")
        while True:
            if died := ended(procs.values()):
                for line in died:
                    print(f"pack_cell: {line}", file=sys.stderr)
                print(f"pack_cell: node logs in {logs}", file=sys.stderr)
                status = NODE_DIED
                break
            time.sleep(0.2)
    except KeyboardInterrupt:
        print("pack_cell: stopped", file=sys.stderr)
    finally:
        for node in procs.values():
            node.stop()
    return status


def _summarise(folder: Path, seconds: float, ordered: int) -> int:
    """Print the order's outcome against the ``ordered`` items (not the report's count, which holds
    only the items done so far); 0 if every one was placed, 2 if not, 1 if there is no report."""
    results = folder / "results.json"
    if not results.is_file():
        print(f"pack_cell: no report in {folder}", file=sys.stderr)
        return 1
    data = json.loads(results.read_text())
    s = data["summary"]
    pct = lambda v: "n.a." if v is None else f"{100 * v:.0f} %"  # noqa: E731
    missing = ordered - s["items"]
    print(
        f"pack_cell: {s['placed']}/{ordered} items placed in {seconds:.1f} s "
        f"(stable {pct(s['stable_rate'])}, plausible {pct(s['plausible_rate'])}, "
        f"MS < MD {pct(s['ms_lt_md_rate'])})"
        + (f"; {missing} never attempted" if missing > 0 else "")
        + f"; report: {folder / 'report.md'}"
    )
    return 0 if s["placed"] == ordered else 2


if __name__ == "__main__":
    raise SystemExit(main())
