"""The report of one packed order: results.json, report.md (a table per item) and PNG figures.

ROS-free: it takes the PackedItem payloads the packer node publishes, so the same report can be
written from a recorded topic or a notebook. Files are written atomically (temporary + rename).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pack_affordance.inference.heatmap import Heatmap
from pack_affordance.inference.heatmap_figure import save_heatmap_png
from pack_msgs_py.box import DEFAULT_BOX, BoxSpec
from pack_msgs_py.cloud_files import atomic_write
from pack_msgs_py.payloads import PackedItem, SceneItemState


def _fmt(value: float | None, digits: int = 3) -> str:
    return (
        "n.a." if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"
    )


def _yes(flag: bool | None) -> str:
    return "n.a." if flag is None else ("yes" if flag else "no")


def twin_cell(i: PackedItem) -> str:
    """What the twin said before the drop: candidates checked, the rank executed, its verdict."""
    if not i.checked:
        return "off"
    verdict = "accepted" if i.twin_accepted else "none accepted"
    rule = f" ({i.rule_checked} the twin's own)" if i.rule_checked else ""
    source = "the twin's place" if i.chosen_from == "rule" else "the network's"
    how = f"#{i.chosen_rank} {verdict} ({i.twin_clause}; {source})"
    return f"{i.checked} checked{rule}, {how}, {i.verify_s:.2f} s"


def order_summary(items: Sequence[PackedItem]) -> dict:
    """Rates and mean timings over an order's items (n.a. rates are over the items where defined)."""
    placed = [i for i in items if i.placed]
    defined = [i for i in placed if i.ms_lt_md is not None]

    def rate(hits: int, n: int) -> float | None:
        return hits / n if n else None

    def mean(values: list[float]) -> float | None:
        return float(np.mean(values)) if values else None

    return {
        "items": len(items),
        "placed": len(placed),
        "stable_rate": rate(sum(i.stable for i in placed), len(placed)),
        "plausible_rate": rate(sum(i.plausible for i in placed), len(placed)),
        "stable_and_plausible_rate": rate(sum(i.stable and i.plausible for i in placed), len(placed)),
        "ms_lt_md_rate": rate(sum(bool(i.ms_lt_md) for i in defined), len(defined)),
        "ms_lt_md_defined": len(defined),
        "mean_ms": mean([i.ms for i in placed if i.ms is not None]),
        "mean_md": mean([i.md for i in placed if i.md is not None]),
        "mean_total_s": mean([i.total_s for i in placed]),
        "mean_predict_s": mean([i.predict_s for i in placed]),
    }


def markdown_report(order_id: str, order: Sequence[str], items: Sequence[PackedItem], meta: dict) -> str:
    s = order_summary(items)
    lines = [
        f"# Packing report: order {order_id}",
        "",
        f"Order ({len(order)} items): {', '.join(order)}.",
        f"Model: {meta.get('checkpoint', '?')}; scene reset: {meta.get('reset', '?')}; "
        + (f"retries: {meta['retries']}; " if "retries" in meta else "")
        + f"packed {s['placed']} of {s['items']} items in {meta.get('seconds', float('nan')):.1f} s.",
        "",
        "MS / MD (thesis eq. 3.1-3.2): xy distance (m) from the predicted position to the nearest centre "
        "of an item of the same / the other hard-soft class already in the box, the classes the rule "
        "judges by; n.a. where the box holds no item of that class (MS n.a.: the first of its class, "
        "which the rule wants far from the other class, clause far_from_other; both n.a.: an empty box, "
        "clause corner). Hard stackable items count as a soft item's class only where it came to rest "
        "on one (thesis 3.3's special case; the rule allows it, clause on_item); beside one on the floor "
        "they are the other class. MS < MD is the thesis's test (eq. 3.3); the rule asks more of a place "
        "on the floor: beside its class (near_same) and 2 cm clear of the other class. Plausible: the "
        "training data's rule, judged where the item came to rest; clause: the rule's clause that "
        "decided. Twin: the candidates the physics twin of the box checked before the drop, the rank of "
        "the one executed and the twin's verdict on it (beside it, stable / plausible: the real drop's).",
        "",
        "| # | item | class | x | y | yaw (deg) | score | attempts | twin | stable | MS | MD | MS < MD "
        "| plausible | clause | predict (s) | total (s) | note |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i in items:
        lines.append(
            f"| {i.index + 1} | {i.item} | {'hard' if i.hard else 'soft'} | {i.x:+.3f} | {i.y:+.3f} "
            f"| {math.degrees(i.yaw):.0f} | {i.score:.2f} | {i.attempts} | {twin_cell(i)} | {_yes(i.stable)} "
            f"| {_fmt(i.ms)} "
            f"| {_fmt(i.md)} | {_yes(i.ms_lt_md)} | {_yes(i.plausible)} | {i.clause} | {i.predict_s:.2f} "
            f"| {i.total_s:.2f} | {i.error or ('' if i.placed else 'not placed')} |"
        )
    pct = lambda v: "n.a." if v is None else f"{100 * v:.0f} %"  # noqa: E731
    lines += [
        "",
        "| stable | plausible | stable and plausible | MS < MD | mean MS | mean MD | mean total (s) |",
        "|---|---|---|---|---|---|---|",
        f"| {pct(s['stable_rate'])} | {pct(s['plausible_rate'])} | {pct(s['stable_and_plausible_rate'])} "
        f"| {pct(s['ms_lt_md_rate'])} (of {s['ms_lt_md_defined']}) | {_fmt(s['mean_ms'])} "
        f"| {_fmt(s['mean_md'])} | {_fmt(s['mean_total_s'], 2)} |",
        "",
    ]
    figures = meta.get("figures", [])
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figures] + [""]
    return "\n".join(lines)


def write_order_report(
    folder: str | Path, order_id: str, order: Sequence[str], items: Sequence[PackedItem], meta: dict
) -> Path:
    """Write results.json and report.md into ``folder``; returns report.md's path."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    data = {
        "order_id": order_id,
        "order": list(order),
        "meta": meta,
        "summary": order_summary(items),
        "items": [i.to_dict() for i in items],
    }
    text = json.dumps(data, indent=2, allow_nan=False)
    atomic_write(out / "results.json", lambda tmp: tmp.write_text(text + "\n"))
    md = markdown_report(order_id, order, items, meta)
    return atomic_write(out / "report.md", lambda tmp: tmp.write_text(md))


def save_packed_box_png(
    path: str | Path,
    xyz: np.ndarray,
    rgb: np.ndarray | None,
    state: Sequence[SceneItemState],
    items: Sequence[PackedItem],
    box: BoxSpec = DEFAULT_BOX,
    title: str = "",
) -> Path:
    """The box from above after the order: the scene cloud, every item labelled with its class, and
    each packed item's predicted position numbered in placement order."""

    from pack_sim.topview import frame_box_axes, new_figure, save_figure

    fig, ax = new_figure(figsize=(6.4, 6))
    order = np.argsort(xyz[:, 2])
    colours = np.asarray(rgb)[order] / 255.0 if rgb is not None else "0.6"
    ax.scatter(xyz[order, 0], xyz[order, 1], c=colours, s=3, linewidths=0)
    for s in state:
        ax.annotate(
            s.instance,
            s.position[:2],
            ha="center",
            va="center",
            fontsize=7,
            bbox=dict(
                boxstyle="round,pad=0.2", fc="white", alpha=0.7, ec="tab:red" if s.hard else "tab:green"
            ),
        )
    for i in items:
        if i.placed:
            ax.scatter(i.x, i.y, marker="x", s=60, c="tab:red" if i.hard else "tab:green", zorder=5)
            ax.annotate(str(i.index + 1), (i.x, i.y), xytext=(4, -10), textcoords="offset points", fontsize=9)
    frame_box_axes(ax, box, title or "packed box (x: predicted positions, red hard, green soft)")
    fig.tight_layout()
    return save_figure(fig, path)


STAGING = ".staging"
"""Subfolder of the reports folder where an order's files are written before they are moved in."""


def safe_name(text: str) -> str:
    """A file-name part from an item name (``apple~3`` -> ``apple_3``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "order"


def describe_item(i: PackedItem) -> str:
    """One line for a log: where the item went and how it is judged, or why it was not placed."""
    if not i.placed:
        return f"#{i.index + 1} {i.item}: NOT PLACED ({i.error})"
    return (
        f"#{i.index + 1} {i.item} ({'hard' if i.hard else 'soft'}) at ({i.x:+.3f}, {i.y:+.3f}): "
        f"{'stable' if i.stable else 'UNSTABLE'}, MS {_fmt(i.ms)} MD {_fmt(i.md)}, "
        f"{'plausible' if i.plausible else 'implausible'} ({i.clause}); {i.total_s:.2f} s"
    )


class ReportFolder:
    """One order's report folder (``reports/<order_id>``). Every file is written into a staging
    folder beside it (``reports/.staging/<order_id>``) and moved in whole, so a kill never leaves
    a temporary file in the report folder."""

    def __init__(self, reports: str | Path, order_id: str, box: BoxSpec = DEFAULT_BOX) -> None:
        self.order_id, self.box = order_id, box
        self.path = Path(reports) / order_id
        self._staging = Path(reports) / STAGING / order_id

    @property
    def staging(self) -> Path:
        """The staging folder (created on first use)."""
        self._staging.mkdir(parents=True, exist_ok=True)
        return self._staging

    def _move_in(self, name: str) -> Path:
        os.replace(self._staging / name, self.path / name)
        return self.path / name

    def write(self, order: Sequence[str], items: Sequence[PackedItem], meta: dict) -> Path:
        """report.md and results.json for the items so far; returns report.md's path."""
        write_order_report(self.staging, self.order_id, order, items, meta)
        self._move_in("results.json")
        return self._move_in("report.md")

    def heatmap_png(
        self,
        index: int,
        name: str,
        xyz: np.ndarray,
        scores: np.ndarray,
        yaw: np.ndarray,
        rgb: np.ndarray | None,
    ) -> Path:
        """One step's heatmap (per-point score and best yaw, as the heatmap cloud carries them)."""
        file = f"step_{index + 1:02d}_{safe_name(name)}.png"
        heatmap = Heatmap.from_point_scores(xyz, scores, yaw)
        save_heatmap_png(self.staging / file, heatmap, rgb, f"step {index + 1}: {name}", self.box)
        return self._move_in(file)

    def packed_box_png(
        self,
        xyz: np.ndarray,
        rgb: np.ndarray | None,
        state: Sequence[SceneItemState],
        items: Sequence[PackedItem],
    ) -> Path:
        """The box from above after the order (save_packed_box_png)."""
        save_packed_box_png(
            self.staging / "packed_box.png", xyz, rgb, state, items, self.box, f"order {self.order_id}"
        )
        return self._move_in("packed_box.png")
