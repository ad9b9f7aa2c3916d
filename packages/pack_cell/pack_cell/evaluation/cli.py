"""evaluate_affordance: the thesis's experiments and success rates, as one report folder.

    evaluate_affordance all --out out/eval                 # everything (about 15 min here)
    evaluate_affordance single novel --out out/eval_single
    evaluate_affordance all --quick --out out/eval_quick   # small samples, a few minutes (CI)
    evaluate_affordance real --recording my_box.bag:apple --out out/eval_real

Experiments: single (thesis 3.3), novel (3.4), held_out (held-out families and recoloured items,
10 scenes each), real (3.5, recordings through the camera path), list (3.6), rates (success rates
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


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="evaluate_affordance", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("experiments", nargs="+", choices=(*EXPERIMENTS, "all"), help="what to run")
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
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    ap.add_argument("--config", default="", help="cell config (the box; default: the shipped cell.yaml)")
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
    from pack_affordance.checkpoint import resolve_checkpoint
    from pack_affordance.inference import AffordancePredictor
    from pack_cell.config import load_cell_config
    from pack_cell.evaluation import experiments as ex
    from pack_cell.evaluation.held_out import held_out_items
    from pack_cell.evaluation.orders import whole_orders
    from pack_cell.evaluation.placers import ModelPlacer, OraclePlacer, RandomStablePlacer
    from pack_cell.evaluation.rates import success_rates
    from pack_cell.evaluation.report import write_report
    from pack_sim.packing_sim import PackingSim

    chosen = (
        EXPERIMENTS if "all" in args.experiments else tuple(e for e in EXPERIMENTS if e in args.experiments)
    )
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
    sim = PackingSim(n_points=10000, box=load_cell_config(args.config).box, catalogue=args.catalogue or None)
    for _, item in recordings:
        sim.library.spec(item)  # unknown item: fail before any work
    paths = {"developed": resolve_checkpoint(args.developed), "baseline": resolve_checkpoint(args.baseline)}
    threads = args.threads or None
    predictors = {name: AffordancePredictor(p, threads=threads) for name, p in paths.items()}
    models = {name: ModelPlacer(name, predictor) for name, predictor in predictors.items()}
    baselines = {"random_stable": RandomStablePlacer(), "oracle": OraclePlacer()}
    ev = ex.Evaluation(sim, models, baselines, out, args.quick, args.seed)
    cell_config = load_cell_config(args.config)
    thesis_order, retries = cell_config.thesis_order, int(cell_config.defaults()["retries"])
    order_placers = {
        **{
            f"{n}{suffix}": ModelPlacer(f"{n}{suffix}", p, retries=r)
            for n, p in predictors.items()
            for suffix, r in (("", 0), ("+retries", retries))
        },
        "oracle": baselines["oracle"],
    }
    runners = {
        "single": lambda: ex.single_items(ev, novel=False),
        "novel": lambda: ex.single_items(ev, novel=True),
        "held_out": lambda: held_out_items(ev),
        "real": lambda: ex.real_data(ev, recordings),
        "list": lambda: ex.packing_lists(ev),
        "rates": lambda: success_rates(ev, {**models, **baselines}),
        "orders": lambda: whole_orders(ev, order_placers, thesis_order),
    }
    sections = []
    for name in chosen:
        t = time.perf_counter()
        sections.append(runners[name]())
        print(f"{name}: {time.perf_counter() - t:.0f} s", file=sys.stderr)
    meta = {
        "command": "evaluate_affordance " + " ".join(_argv(args)),
        "machine": _machine(),
        "seconds": time.perf_counter() - t0,
        "seed": args.seed,
        "quick": args.quick,
        "experiments": list(chosen),
        "checkpoints": {k: p.name for k, p in paths.items()},
    }
    return write_report(out, sections, meta)


def _argv(args: argparse.Namespace) -> list[str]:
    """The arguments that determine the numbers, as a command a reader can run again."""
    parts = list(args.experiments) + ["--out", args.out] + (["--quick"] if args.quick else [])
    parts += ["--seed", str(args.seed)] if args.seed else []
    parts += ["--config", args.config] if args.config else []
    parts += ["--catalogue", args.catalogue] if args.catalogue else []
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
