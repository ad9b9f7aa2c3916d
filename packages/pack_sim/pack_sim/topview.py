"""Top-view figures of a scene: what the camera saw beside the cloud the model gets, items labelled."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from pack_msgs_py.box import BoxSpec
from pack_msgs_py.cloud_files import atomic_write


def new_figure(*grid: int, figsize: tuple[float, float], **subplots: Any) -> tuple[Figure, Any]:
    """A figure and its axes (``Figure.subplots`` arguments) without pyplot: no global backend to
    choose at import, no figure registry to leak from a long-running node."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*grid, **subplots)


def save_figure(fig: Figure, path: str | Path, dpi: int = 100) -> Path:
    """Write a figure as PNG atomically (no half-written image)."""
    return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))


def draw_box_outline(ax, box: BoxSpec) -> None:
    hx, hy = box.half_x, box.half_y
    ax.plot([-hx, hx, hx, -hx, -hx], [-hy, -hy, hy, hy, -hy], color="saddlebrown", lw=1.5)


def frame_box_axes(ax, box: BoxSpec, title: str = "", margin: float = 0.03) -> None:
    """A top view in the box frame: the inner walls, equal axes, a margin around the box, labels."""
    draw_box_outline(ax, box)
    m = max(box.half_x, box.half_y) + margin
    ax.set_xlim(-m, m)
    ax.set_ylim(-m, m)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, box frame)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title, fontsize=9)


def save_topview_png(
    path: str | Path,
    image: np.ndarray,
    xyz: np.ndarray,
    rgb: np.ndarray,
    items: list[dict],
    box: BoxSpec,
    title: str = "",
) -> Path:
    """Camera image (left) and the scene cloud from above in the box frame (right), items labelled.

    `items` are item-state dicts (instance, hard, stackable, position) as PackingWorld.item_states gives.
    """
    fig, (ax_img, ax_cloud) = new_figure(1, 2, figsize=(12, 5.4))
    ax_img.imshow(image)
    ax_img.set_title("camera image")
    ax_img.axis("off")
    order = np.argsort(xyz[:, 2])  # draw high points last so item tops cover the floor
    ax_cloud.scatter(xyz[order, 0], xyz[order, 1], c=rgb[order] / 255.0, s=4, marker="s", linewidths=0)
    draw_box_outline(ax_cloud, box)
    for item in items:
        x, y = item["position"][:2]
        cls = "hard" if item["hard"] else "soft"
        ax_cloud.annotate(
            f"{item['instance']}\n{cls}{' stack' if item['stackable'] else ''}",
            (x, y),
            ha="center",
            va="center",
            fontsize=7,
            bbox=dict(
                boxstyle="round,pad=0.2",
                fc="white",
                alpha=0.75,
                ec="tab:blue" if item["hard"] else "tab:green",
            ),
        )
    ax_cloud.set_aspect("equal")
    margin = 0.02
    ax_cloud.set_xlim(-box.half_x - margin, box.half_x + margin)
    ax_cloud.set_ylim(-box.half_y - margin, box.half_y + margin)
    ax_cloud.set_xlabel("x (m, box frame)")
    ax_cloud.set_ylabel("y (m)")
    ax_cloud.set_title(f"scene cloud, {len(xyz)} points")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
