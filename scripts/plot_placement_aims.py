"""Where a model aimed its single placements, from evaluation journals: one top view per report.

    python scripts/plot_placement_aims.py out/eval_a out/eval_b --labels "as trained" "inside walls" \
        --out docs/figures/placement_aims.png

Every rates scene of each report's journal (all three sets) gives one aim of the chosen placer:
green if stable and plausible, orange if stable but implausible, red if unstable, with the
footprint of each unstable one drawn (its catalogue size turned by the aimed yaw). It shows at a
glance whether failed drops cluster at the walls (the cloud never shows them).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pack_msgs_py.box import BoxSpec
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.geometry import footprint_corners
from pack_sim.topview import frame_box_axes, new_figure, save_figure

COLOURS = {"ok": "tab:green", "implausible": "tab:orange", "unstable": "tab:red"}


def journal_rows(report: Path, placer: str) -> list[dict]:
    """The placer's rows of every rates scene in a report's journal (last entry per unit wins)."""
    rows: dict[str, dict] = {}
    for line in (report / "journal.jsonl").read_text().splitlines():
        entry = json.loads(line)
        if entry["unit"].startswith("rates/") and placer in entry["row"]:
            rows[entry["unit"]] = entry["row"][placer]
    return list(rows.values())


def outcome(row: dict) -> str:
    if not row["stable"]:
        return "unstable"
    return "ok" if row["plausible"] else "implausible"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reports", nargs="+", type=Path, help="evaluation folders with journal.jsonl")
    ap.add_argument("--labels", nargs="*", default=None, help="one title per report (default: folder)")
    ap.add_argument("--placer", default="developed")
    ap.add_argument("--out", type=Path, required=True, help="PNG to write")
    args = ap.parse_args(argv)
    labels = args.labels or [r.name for r in args.reports]
    if len(labels) != len(args.reports):
        ap.error(f"{len(args.reports)} reports but {len(labels)} labels")
    library, box = ItemLibrary(), BoxSpec()
    fig, axes = new_figure(1, len(args.reports), figsize=(4.6 * len(args.reports), 4.8), squeeze=False)
    for ax, report, label in zip(axes[0], args.reports, labels):
        rows = journal_rows(report, args.placer)
        kinds = [outcome(r) for r in rows]
        for kind, colour in COLOURS.items():
            xy = np.array([(r["x"], r["y"]) for r, k in zip(rows, kinds) if k == kind]).reshape(-1, 2)
            ax.scatter(xy[:, 0], xy[:, 1], s=6, color=colour, label=f"{kind} {len(xy)}")
        for r, k in zip(rows, kinds):
            if k == "unstable":
                corners = footprint_corners((r["x"], r["y"]), library.spec(r["item"]).size, r["yaw"])
                ring = np.vstack([corners, corners[:1]])
                ax.plot(ring[:, 0], ring[:, 1], color="tab:red", lw=0.5, alpha=0.5)
        frame_box_axes(ax, box, f"{label}: {args.placer}, {len(rows)} scenes", margin=0.08)
        ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    save_figure(fig, args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
