"""evaluate_affordance: the thesis's experiments and success rates, as one report folder.

    evaluate_affordance all --out out/eval                 # everything (about an hour here)
    evaluate_affordance single novel --out out/eval_single
    evaluate_affordance all --quick --out out/eval_quick   # small samples, a few minutes (CI)
    evaluate_affordance real --recording my_box.bag:apple --out out/eval_real
    evaluate_affordance rates orders --engine ray --address auto --out out/eval_cluster
    evaluate_affordance items --catalogue my_items.yaml --out out/eval_items

Experiments: single (thesis 3.3), novel (3.4), held_out (held-out families and recoloured items,
10 scenes each), items (your own items from --catalogue, as held_out; in "all" when a catalogue
file is given), real (3.5, recordings through the camera path), list (3.6), rates (success rates
in distribution, held out and recoloured, with 95 % intervals, four placers), orders (whole orders
from an empty box, with and without retries, against the oracle). Writes report.md, results.json
and figures/ into --out; seeded, so the same command gives the same numbers.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

EXPERIMENTS = ("single", "novel", "held_out", "real", "list", "rates", "orders")
OWN_ITEMS = "items"
"""Your own items (--catalogue FILE), as held_out evaluates the held-out families; part of "all" when
a catalogue file is given."""


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    from pack_affordance.cli import add_box_turns_option

    ap = argparse.ArgumentParser(
        prog="evaluate_affordance", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("experiments", nargs="+", choices=(*EXPERIMENTS, OWN_ITEMS, "all"), help="what to run")
    ap.add_argument("--out", default="out/eval", help="report folder")
    ap.add_argument(
        "--quick", action="store_true", help="small samples (CI): checks the pipeline, not the model"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--developed", default="developed", help="checkpoint of the developed model")
    ap.add_argument("--baseline", default="baseline", help="checkpoint of the baseline")
    ap.add_argument(
        "--recording",
        action="append",
        default=[],
        metavar="PATH:ITEM",
        help="a user recording (.bag file or ROS 2 bag folder) and the item to score in it (real)",
    )
    ap.add_argument(
        "--record",
        action="store_true",
        help="orders: a Rerun recording of each whole order that failed, <out>/recordings/<placer>/"
        "order_<index>_<items>.rrd (rerun FILE opens it; local engine; orders reused from the journal are "
        "not packed again, so not recorded)",
    )
    ap.add_argument("--threads", type=int, default=0, help="torch threads per model (0: torch's default)")
    add_box_turns_option(ap, "both models'")
    ap.add_argument(
        "--engine",
        choices=["local", "ray"],
        default="local",
        help="ray: the rates scenes and whole orders as Ray tasks (one CPU each; the same rows as a local "
        "run with the same --threads)",
    )
    ap.add_argument("--address", default=None, help="--engine ray: the cluster to join (auto, HOST:6379)")
    ap.add_argument(
        "--workers", type=int, default=None, help="--engine ray without --address: CPUs of a local Ray"
    )
    ap.add_argument("--config", default="", help="cell config (the box; default: the shipped cell.yaml)")
    ap.add_argument(
        "--no-twin",
        action="store_true",
        help="leave out the placers that check candidates in the box's twin (developed+twin, proposals+twin)",
    )
    ap.add_argument(
        "--catalogue", default="", help="YAML file of your own items (--recording ITEM may be one)"
    )
    return ap.parse_args(argv)


def _machine() -> str:
    model = ""
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), "")
    except OSError:
        pass
    import os

    return f"{model or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def run(args: argparse.Namespace) -> Path:
    from pack_affordance.network.checkpoint import resolve_checkpoint
    from pack_cell.config import load_cell_config
    from pack_cell.evaluation import experiments as ex
    from pack_cell.evaluation.fanout import EvalSetup, RayRunner, build, setup_dict
    from pack_cell.evaluation.held_out import held_out_items, own_items, user_items
    from pack_cell.evaluation.journal import JOURNAL, Journal, checkpoint_tags, journal_key
    from pack_cell.evaluation.orders import whole_orders
    from pack_cell.evaluation.rates import success_rates
    from pack_cell.evaluation.report import write_report

    every = (*EXPERIMENTS[:3], OWN_ITEMS, *EXPERIMENTS[3:])  # your items beside the held-out ones
    everything = tuple(e for e in every if e != OWN_ITEMS or args.catalogue)
    chosen = everything if "all" in args.experiments else tuple(e for e in every if e in args.experiments)
    if OWN_ITEMS in chosen and not args.catalogue:
        raise ValueError("evaluate_affordance items needs --catalogue FILE (your own items)")
    recordings = []
    for spec in args.recording:
        path, sep, item = spec.rpartition(":")
        if not sep or not path or not item:
            raise ValueError(f"--recording wants PATH:ITEM, got {spec!r}")
        if not Path(path).exists():
            raise FileNotFoundError(f"recording {path} does not exist")
        recordings.append((Path(path), item))
    t0 = time.perf_counter()
    out = Path(args.out)
    cell_config = load_cell_config(args.config)
    paths = {"developed": resolve_checkpoint(args.developed), "baseline": resolve_checkpoint(args.baseline)}
    setup = EvalSetup(
        developed=str(paths["developed"]),
        baseline=str(paths["baseline"]),
        box=cell_config.box,
        catalogue=args.catalogue,
        seed=args.seed,
        quick=args.quick,
        retries=cell_config.retries,
        threads=args.threads,
        box_turns=args.box_turns,
        settings=cell_config.placement_settings(),
        twin=not args.no_twin,
    )
    if args.record and args.engine != "local":
        raise ValueError("--record needs the local engine (Ray workers write no recordings)")
    ev, rate_placers, order_placers = build(setup, out)
    ev.record = out / "recordings" if args.record else None
    for _, item in recordings:
        ev.sim.library.spec(item)  # unknown item: fail before any work
    runner = RayRunner(setup, args.address, args.workers) if args.engine == "ray" else None
    journal = Journal(out / JOURNAL, journal_key(setup_dict(setup), paths), checkpoint_tags(paths))
    runners = {
        "single": lambda: ex.single_items(ev, novel=False),
        "novel": lambda: ex.single_items(ev, novel=True),
        "held_out": lambda: held_out_items(ev),
        OWN_ITEMS: lambda: user_items(ev, own_items(ev.sim.library.catalogue)),
        "real": lambda: ex.real_data(ev, recordings),
        "list": lambda: ex.packing_lists(ev),
        "rates": lambda: success_rates(ev, rate_placers, runner.run_scenes if runner else None, journal),
        "orders": lambda: whole_orders(
            ev, order_placers, cell_config.thesis_order, runner.run_orders if runner else None, journal
        ),
    }

    def meta(done: list[str]) -> dict:
        return {
            "command": "evaluate_affordance " + " ".join(_argv(args)),
            "machine": _machine(),
            "seconds": time.perf_counter() - t0,
            "seed": args.seed,
            "quick": args.quick,
            "experiments": list(chosen),
            "pending": [e for e in chosen if e not in done],
            "journal_rows_reused": journal.reused,
            "checkpoints": {k: p.name for k, p in paths.items()},
            "engine": args.engine,
            "setup": setup_dict(setup),
        }

    sections, done = [], []
    try:
        for name in chosen:
            t = time.perf_counter()
            sections.append(runners[name]())
            done.append(name)
            print(f"{name}: {time.perf_counter() - t:.0f} s", file=sys.stderr)
            report = write_report(out, sections, meta(done))  # what is done survives what follows
    finally:
        if runner is not None:
            runner.close()
    return report


def _argv(args: argparse.Namespace) -> list[str]:
    """The arguments that determine the numbers, as a command a reader can run again."""
    parts = list(args.experiments) + ["--out", args.out] + (["--quick"] if args.quick else [])
    parts += ["--seed", str(args.seed)] if args.seed else []
    parts += ["--config", args.config] if args.config else []
    parts += ["--catalogue", args.catalogue] if args.catalogue else []
    parts += ["--box-turns", str(args.box_turns)] if args.box_turns != 1 else []
    for flag, value in (("--developed", args.developed), ("--baseline", args.baseline)):
        parts += [flag, value] if value != flag[2:] else []
    return parts + [f"--recording {r}" for r in args.recording]


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        report = run(args)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"report: {report}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
