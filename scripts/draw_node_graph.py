"""Draw the cell's node graph (nodes, topics, services, the action) as docs/figures/node_graph.png.

The names come from pack_msgs_py.names, so the picture cannot drift from the contract:

    .venv/bin/python scripts/draw_node_graph.py [--out docs/figures/node_graph.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

from pack_msgs_py import names
from pack_sim.topview import new_figure, save_figure

NODES = {  # name: (x, y, package, colour)
    "sim_node": (0.16, 0.70, "pack_sim", "#d9ead3"),
    "camera_node": (0.16, 0.22, "pack_perception", "#fce5cd"),
    "affordance_node": (0.52, 0.46, "pack_affordance", "#cfe2f3"),
    "packer_node": (0.86, 0.70, "pack_cell", "#ead1dc"),
}
W, H = 0.2, 0.1

# (from xy, to xy, topics, label xy, arc): arrows between box edges, labels beside them
EDGES = [
    ((0.22, 0.65), (0.45, 0.51), [names.SCENE_CLOUD_TOPIC, names.ITEM_CLOUD_TOPIC], (0.25, 0.56), 0.0),
    ((0.22, 0.27), (0.45, 0.41), [names.SCENE_CLOUD_TOPIC + " (camera source)"], (0.36, 0.29), 0.0),
    ((0.59, 0.51), (0.80, 0.65), [names.PREDICTION_TOPIC, names.HEATMAP_TOPIC], (0.74, 0.54), 0.0),
    (
        (0.80, 0.755),
        (0.22, 0.755),
        [f"services: {names.PRESENT_SERVICE}", names.PLACE_SERVICE, names.RESET_SERVICE],
        (0.51, 0.9),
        0.3,
    ),
    ((0.26, 0.70), (0.76, 0.70), [names.PLACE_RESULT_TOPIC, names.SCENE_STATE_TOPIC], (0.51, 0.635), 0.0),
]
OUTSIDE = [  # (anchor node, text, start xy, end xy)
    ("camera_node", f"driver / recording\n{names.REALSENSE_CLOUD_TOPIC}", (0.16, 0.02), (0.16, 0.17)),
    ("packer_node", f"orders in (action): {names.PACK_ORDER_ACTION}", (0.86, 0.98), (0.86, 0.75)),
    (
        "packer_node",
        f"out: {names.PACK_ITEM_RESULT_TOPIC}\n{names.PACK_RESULT_TOPIC}\nreport folder (report.md, PNGs)",
        (0.86, 0.65),
        (0.86, 0.38),
    ),
    (
        "affordance_node",
        f"RViz: {names.BEST_PLACEMENT_TOPIC}\n{names.TOP_K_TOPIC}",
        (0.52, 0.41),
        (0.52, 0.22),
    ),
]


def draw(out: Path) -> Path:
    fig, ax = new_figure(figsize=(13, 7.2))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    for name, (x, y, package, colour) in NODES.items():
        ax.add_patch(
            FancyBboxPatch(
                (x - W / 2, y - H / 2), W, H, boxstyle="round,pad=0.01", fc=colour, ec="0.3", lw=1.2, zorder=2
            )
        )
        ax.text(x, y + 0.012, name, ha="center", va="center", fontsize=12, weight="bold", zorder=3)
        ax.text(x, y - 0.025, package, ha="center", va="center", fontsize=9, color="0.3", zorder=3)
    for start, end, topics, (tx, ty), arc in EDGES:
        ax.add_patch(
            FancyArrowPatch(
                start,
                end,
                connectionstyle=f"arc3,rad={arc}",
                arrowstyle="-|>",
                mutation_scale=16,
                lw=1.3,
                color="0.25",
                shrinkA=0,
                shrinkB=0,
                zorder=2.5,
            )
        )
        ax.text(tx, ty, "\n".join(topics), ha="center", va="center", fontsize=8.5, zorder=4)
    for _, text, start, end in OUTSIDE:
        ax.annotate(
            "",
            xy=end,
            xytext=start,
            arrowprops={"arrowstyle": "-|>", "color": "0.5", "lw": 1.0, "linestyle": "--"},
        )
        ax.text(start[0] + 0.012, (start[1] + end[1]) / 2, text, fontsize=8, color="0.35", va="center")
    ax.set_title(
        "The packing cell: nodes, topics, services and the PackOrder action (types: pack_interfaces)",
        fontsize=11,
    )
    return save_figure(fig, out, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="docs/figures/node_graph.png")
    print(draw(Path(ap.parse_args().out)))


if __name__ == "__main__":
    main()
