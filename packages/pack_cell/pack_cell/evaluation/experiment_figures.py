"""The evaluation's PNG figures: placements with MS/MD arrows, rates with error bars, first-item wall
gaps, clusters."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.patches import Circle

from pack_affordance.inference.heatmap_figure import draw_affordance
from pack_cell.evaluation.placers import Placement
from pack_cell.evaluation.statistics import ClusterCentres
from pack_msgs_py.box import DEFAULT_BOX, BoxSpec
from pack_sim.plausibility import (
    SceneItem,
    nearest_of_each_class,
)
from pack_sim.topview import frame_box_axes, new_figure, save_figure

HARD, SOFT = "tab:red", "tab:green"


def draw_items(ax, items: Sequence[SceneItem], label: bool = True) -> None:
    """Scene items as footprint circles coloured by class (red hard, green soft)."""
    for s in items:
        colour = HARD if s.hard else SOFT
        ax.add_patch(Circle(s.position[:2], s.footprint_radius * 0.7, fc=colour, alpha=0.25, ec=colour))
        if label:
            ax.annotate(s.name, s.position[:2], ha="center", va="center", fontsize=6)


def save_placement_png(
    path: str | Path, placements: Sequence[Placement], title: str = "", box: BoxSpec = DEFAULT_BOX
) -> Path:
    """One panel per placer: the scene (its cloud where the placer saw one), the position it chose
    (star), and the MS (green) and MD (red) arrows to the nearest item of each class."""
    fig, axes = new_figure(1, len(placements), figsize=(5.2 * len(placements), 5.2), squeeze=False)
    for ax, p in zip(axes[0], placements):
        if p.heatmap is not None:
            draw_affordance(fig, ax, p.heatmap, size=1.5)
        draw_items(ax, p.scene_before)
        same, other, special = nearest_of_each_class(
            p.xy, p.hard, p.scene_before, special_case=p.distances.special_case
        )
        for target, colour in ((same, SOFT), (other, HARD)):  # MS green, MD red
            if target is not None:
                ax.annotate(
                    "", target.position[:2], p.xy, arrowprops=dict(arrowstyle="->", color=colour, lw=2)
                )
        ax.scatter(*p.xy, marker="*", s=260, c="tab:blue", edgecolors="white", zorder=5)
        d = p.distances
        fmt = lambda v: "n.a." if v is None else f"{v:.3f}"  # noqa: E731
        frame_box_axes(
            ax,
            box,
            f"{p.placer}: {p.item} ({'hard' if p.hard else 'soft'}), MS {fmt(d.ms)} MD {fmt(d.md)}"
            f"{' *' if special else ''}\n{'stable' if p.stable else 'UNSTABLE'}, "
            f"{'plausible' if p.plausible else 'implausible'} ({p.clause})",
        )
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def save_rates_png(
    path: str | Path, rates: dict[str, dict[str, dict]], metrics: Sequence[str], title: str
) -> Path:
    """Grouped bars: one group per metric, one bar per placer, 95 % interval as error bars."""
    placers = list(rates)
    fig, ax = new_figure(figsize=(2.2 + 1.9 * len(metrics), 4.6))
    width = 0.8 / len(placers)
    for i, name in enumerate(placers):
        values = [rates[name][m]["rate"] for m in metrics]
        low = [v - rates[name][m]["low"] for v, m in zip(values, metrics)]
        high = [rates[name][m]["high"] - v for v, m in zip(values, metrics)]
        x = np.arange(len(metrics)) + (i - (len(placers) - 1) / 2) * width
        ax.bar(x, values, width, yerr=[low, high], capsize=3, label=name)
    ax.set_xticks(np.arange(len(metrics)), [m.replace("_", " ") for m in metrics], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate (95 % Wilson interval)")
    ax.axhline(0.9, color="0.5", lw=0.8, ls="--")
    ax.legend(fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=len(placers), frameon=False)
    ax.set_title(title, fontsize=10, pad=24)
    fig.tight_layout()
    return save_figure(fig, path)


def save_checks_png(path: str | Path, curves: dict[str, dict[int, dict]], title: str) -> Path:
    """Success (stable and plausible) against the number of candidates the twin may check, one line
    per placer, 95 % intervals as a band: how many checks a ranking needs."""
    fig, ax = new_figure(figsize=(5.6, 4.2))
    for name, curve in curves.items():
        ns = sorted(curve)
        rate = [curve[n]["rate"] for n in ns]
        ax.plot(ns, rate, marker="o", label=name)
        ax.fill_between(ns, [curve[n]["low"] for n in ns], [curve[n]["high"] for n in ns], alpha=0.15)
    ax.set_xscale("log", base=2)
    ax.set_xticks(sorted({n for c in curves.values() for n in c}))
    ax.get_xaxis().set_major_formatter(lambda v, _pos: f"{v:g}")
    ax.set_xlabel("candidates the twin may check")
    ax.set_ylabel("stable and plausible")
    ax.set_ylim(0, 1.05)
    ax.axhline(0.98, color="0.5", lw=0.8, ls="--")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def save_gaps_png(path: str | Path, gaps: dict[str, list[float]], tolerance: float, title: str) -> Path:
    """One row of dots per placer: each order's first-item farther wall gap (cm), the rule's corner
    tolerance as a line, the median as a bar; the eye sees at once which side of the line they fall."""
    names = list(gaps)
    fig, ax = new_figure(figsize=(7.0, 1.0 + 0.55 * len(names)))
    rng = np.random.default_rng(0)
    for i, name in enumerate(names):
        g = 100 * np.asarray(gaps[name], float)
        if len(g):
            ax.scatter(g, i + rng.uniform(-0.15, 0.15, len(g)), s=14, alpha=0.7)
            ax.plot([np.median(g)] * 2, [i - 0.3, i + 0.3], color="k", lw=2)
    ax.axvline(100 * tolerance, color="tab:red", lw=1, ls="--")
    ax.set_xlim(left=min([0.0, *(100 * v for g in gaps.values() for v in g)]) - 0.2)
    ax.set_yticks(np.arange(len(names)), names, fontsize=8)
    ax.set_ylim(len(names) - 0.4, -0.9)  # the first placer on top, room for the line's label
    ax.text(
        100 * tolerance, -0.75, f" corner tolerance {100 * tolerance:.0f} cm", color="tab:red", fontsize=8
    )
    ax.set_xlabel("farther wall gap of the first item at rest (cm); black bar: median")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


SECOND_ITEM_KINDS = {"same_class": "same class", "other_class": "other class"}


def save_second_item_png(
    path: str | Path, aims: dict[str, dict[str, list[tuple[bool, float]]]], title: str
) -> Path:
    """Per placer, a row of dots for second items of the first item's class and one for the other
    class: how far each was aimed from the first (cm), green where it went right, red where not;
    a placer that tells the classes apart puts the two rows on opposite sides."""
    rows = [
        (f"{name}: {label}", aims[name][key]) for name in aims for key, label in SECOND_ITEM_KINDS.items()
    ]
    fig, ax = new_figure(figsize=(7.0, 1.0 + 0.4 * len(rows)))
    rng = np.random.default_rng(0)
    for i, (_, points) in enumerate(rows):
        for ok, d in points:
            ax.scatter(100 * d, i + rng.uniform(-0.15, 0.15), s=14, alpha=0.8, c=SOFT if ok else HARD)
    ax.set_yticks(np.arange(len(rows)), [label for label, _ in rows], fontsize=8)
    ax.set_ylim(len(rows) - 0.5, -0.5)
    ax.set_xlim(left=0)
    ax.set_xlabel("aimed from the first item (cm, centres); green: right, red: wrong")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def save_clusters_png(
    path: str | Path,
    finals: dict[str, tuple[list[SceneItem], ClusterCentres]],
    title: str,
    box: BoxSpec = DEFAULT_BOX,
) -> Path:
    """The box after a whole order, per placer, with the hard (blue) and soft (orange) cluster centres."""
    fig, axes = new_figure(1, len(finals), figsize=(5 * len(finals), 5), squeeze=False)
    for ax, (name, (items, centres)) in zip(axes[0], finals.items()):
        draw_items(ax, items)
        for centre, colour, label in (
            (centres.hard, "tab:blue", "hard centre"),
            (centres.soft, "tab:orange", "soft centre"),
        ):
            if centre is not None:
                ax.scatter(*centre, s=120, c=colour, edgecolors="k", zorder=5, label=label)
        sep = centres.separation
        frame_box_axes(ax, box, f"{name}: centres {'n.a.' if sep is None else f'{sep:.3f} m'} apart")
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)
