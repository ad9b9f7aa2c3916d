"""A small network configuration, so tests train and infer in a second or two."""

from __future__ import annotations

from pack_affordance.network.model import ModelConfig, SALayer

SMALL = ModelConfig(
    f1=32,
    f2=32,
    f3=32,
    fg=32,
    scene_points=1024,
    item_points=256,
    kernel_points=32,
    query_points=64,
    scene_sa=(
        SALayer(128, 0.05, 16, (16, 16, 32)),
        SALayer(32, 0.1, 16, (32, 32, 64)),
        SALayer(8, 0.2, 8, (64, 64, 64)),
        SALayer(4, 0.4, 4, (64, 64, 64)),
    ),
    scene_fp=((64, 64), (64, 64), (64, 32), (32, 32)),
    item_sa=(SALayer(64, 0.03, 16, (16, 16, 32)), SALayer(16, 0.06, 16, (32, 32, 64))),
    item_global=(64, 64, 64),
    item_fp=((64, 64), (64, 32), (32, 32)),
    kernel_widths=(32, 32, 32),
    critic_hidden=32,
)
