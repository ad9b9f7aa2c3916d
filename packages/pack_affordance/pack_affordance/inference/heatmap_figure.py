"""PNG figures of affordance heatmaps: the scene from above, coloured by affordance, best point marked."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pack_affordance.inference.heatmap import Heatmap
from pack_msgs_py.box import DEFAULT_BOX, BoxSpec


def draw_affordance(fig, ax, heatmap: Heatmap, size: float = 2.0) -> None:
    """The scene points from above coloured by affordance (higher points drawn last), with a colour bar."""
    xyz = heatmap.xyz
    order = np.argsort(xyz[:, 2])
    sc = ax.scatter(
        xyz[order, 0],
        xyz[order, 1],
        c=heatmap.scores[order],
        cmap="viridis",
        vmin=0,
        vmax=1,
        s=size,
        linewidths=0,
    )
    fig.colorbar(sc, ax=ax, fraction=0.046, pad=0.04, label="affordance")


def save_heatmap_png(
    path: str | Path,
    heatmap: Heatmap,
    rgb: np.ndarray | None,
    title: str = "",
    box: BoxSpec = DEFAULT_BOX,
    top_k: int = 5,
) -> Path:
    """Left: the scene's colours from above (if given); right: affordance, best (star) and top k."""

    from pack_sim.topview import frame_box_axes, new_figure, save_figure

    xyz = heatmap.xyz
    order = np.argsort(xyz[:, 2])  # draw higher points last, as seen from above
    panels = 2 if rgb is not None else 1
    fig, axes = new_figure(1, panels, figsize=(5.5 * panels + 1, 5.2), squeeze=False)
    axes = axes[0]
    if rgb is not None:
        axes[0].scatter(xyz[order, 0], xyz[order, 1], c=np.asarray(rgb)[order] / 255.0, s=2, linewidths=0)
        axes[0].set_title("scene (camera colours)")
    ax = axes[-1]
    draw_affordance(fig, ax, heatmap)
    top = heatmap.top_k(top_k)
    for rank, i in enumerate(top[1:], start=2):
        ax.scatter(*xyz[i, :2], s=110, facecolors="none", edgecolors="red", linewidths=1.5, zorder=4)
        ax.annotate(
            str(rank),
            xyz[i, :2],
            xytext=(6, 6),
            textcoords="offset points",
            color="red",
            fontsize=9,
            zorder=4,
        )
    b = heatmap.best_xyz
    ax.scatter(*b[:2], marker="*", s=320, c="red", edgecolors="white", linewidths=1.2, zorder=5)
    ax.set_title(
        f"star: best ({b[0]:+.3f}, {b[1]:+.3f}, {b[2]:.3f}) m, "
        f"yaw {np.degrees(heatmap.best_yaw):.0f} deg, a = {heatmap.best_score:.2f}",
        fontsize=10,
    )
    for a in axes:
        frame_box_axes(a, box)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)
