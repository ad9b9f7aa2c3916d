"""Several trained networks scoring as one: the mean of their logits.

Why: networks trained on the same recipe with another seed or another draw of the data disagree
on a share of the scenes (retrains moved the success rates by several points either way, in
different scenes), and averaging their logits removes part of that disagreement. An ensemble
costs one scene backbone and kernel pass per member. It is a network like any other to its users:
`dense_affordance`, `AffordancePredictor`, validation and the evaluation take it as they take an
`AffordanceNet`, and it is saved as one checkpoint (`pack_affordance.network.checkpoint.save_ensemble`,
`scripts/make_ensemble.py`), so the node's `checkpoint` parameter and `--developed` take it too.

The members see the same inputs: one scene subset, one item subset, one set of query points, so
they must agree on the fields that pick them (`INPUT_FIELDS`); their widths, kernels and scene
reads may differ.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from pack_affordance.network.model import AffordanceNet, ItemEncoding, ModelConfig, SceneEncoding

# The config fields that decide what a network is given (features and point counts): equal in every member.
INPUT_FIELDS = ("features", "scene_points", "item_points", "query_points")


class EnsembleNet(nn.Module):
    """The mean of its members' logits, with AffordanceNet's inference and trial-scoring interface."""

    def __init__(self, members: Sequence[AffordanceNet]):
        super().__init__()
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least two members, got {len(members)}")
        first = members[0].config
        for i, member in enumerate(members):
            for field in INPUT_FIELDS:
                a, b = getattr(first, field), getattr(member.config, field)
                if a != b:
                    raise ValueError(f"ensemble member {i} has {field} {b!r}, member 0 has {a!r}")
            if member.config.factored:
                raise ValueError(f"ensemble member {i} is a factored model; members score one logit")
        self.members = nn.ModuleList(members)

    @property
    def config(self) -> ModelConfig:
        """The first member's config: what every member agrees on (INPUT_FIELDS) is read from it."""
        return self.members[0].config

    def item(self, xyz: torch.Tensor, feats: torch.Tensor) -> tuple[ItemEncoding, ...]:
        return tuple(m.item(xyz, feats) for m in self.members)

    def encode_scene(
        self, xyz: torch.Tensor, feats: torch.Tensor
    ) -> tuple[tuple[SceneEncoding, ...], tuple[torch.Tensor, ...]]:
        encoded = [m.encode_scene(xyz, feats) for m in self.members]
        return tuple(e for e, _ in encoded), tuple(s for _, s in encoded)

    def score_yaws(
        self,
        enc: tuple[SceneEncoding, ...],
        support_feats: tuple[torch.Tensor, ...],
        item: tuple[ItemEncoding, ...],
        query_xyz: torch.Tensor,
        query_feats: torch.Tensor,
        yaws: tuple[float, ...],
    ) -> torch.Tensor:
        """Logits (Y, B, Q): the members' `score_yaws`, averaged."""
        total = 0.0
        for m, e, s, i in zip(self.members, enc, support_feats, item, strict=True):
            total = total + m.score_yaws(e, s, i, query_xyz, query_feats, yaws)
        return total / len(self.members)

    def forward(
        self,
        scene_xyz: torch.Tensor,
        scene_feats: torch.Tensor,
        item_xyz: torch.Tensor,
        item_feats: torch.Tensor,
        query_xyz: torch.Tensor,
        query_feats: torch.Tensor,
        yaw: torch.Tensor,
    ) -> torch.Tensor:
        """Trial logits (B, Q), as AffordanceNet.forward (validation); an ensemble is not trained."""
        args = (scene_xyz, scene_feats, item_xyz, item_feats, query_xyz, query_feats, yaw)
        return sum(m(*args) for m in self.members) / len(self.members)


def members_of(model: nn.Module) -> tuple[AffordanceNet, ...]:
    """The networks a model scores with: an ensemble's members, or the model itself."""
    return tuple(model.members) if isinstance(model, EnsembleNet) else (model,)
