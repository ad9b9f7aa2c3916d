"""dataset_stats: per-item and per-label counts of a generated dataset, and a PNG of them.

dataset_stats data/variety                       # prints the tables, writes data/variety/stats.png
dataset_stats data/variety --png /tmp/s.png --json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pack_sim.datagen.dataset import DatasetError, DatasetReader
from pack_sim.datagen.stats import dataset_stats, format_stats, save_stats_png


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="dataset_stats", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("dataset", help="dataset folder (with manifest.json)")
    parser.add_argument("--png", default=None, help="figure path (default: <dataset>/stats.png)")
    parser.add_argument("--json", action="store_true", help="print the statistics as JSON")
    parser.add_argument(
        "--allow-incomplete", action="store_true", help="report on a dataset still being made"
    )
    args = parser.parse_args(argv)
    try:
        reader = DatasetReader(args.dataset, require_complete=not args.allow_incomplete)
        stats = dataset_stats(reader)
        png = save_stats_png(args.png or Path(args.dataset) / "stats.png", reader, stats)
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(stats, indent=2) if args.json else format_stats(stats))
    print(f"figure: {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
