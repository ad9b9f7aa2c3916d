"""Auxiliary semantic targets: what the packing rule reads off a scene, taught to the backbones.

The rule decides by classes and distances: is the item hard or soft, how far is the nearest item
of either class. A placement trial says none of that directly; it gives one bit at one point, and
with an item's look independent of its class (variety data) the network must find the classes in
the geometry from those bits alone. A model with ``semantic_aux`` also learns, from every scene
point the backbone samples:

- each scene point's class (the box, a hard item, a soft item), from the scene features F_S;
- each scene point's distance (in x and y) to the nearest hard and the nearest soft item's points,
  clipped at FIELD_RANGE, from F_S;
- the acting item's labels (hard, stackable), from its global feature F_g;

so that F_S at a query point carries the distances and F_g the class the critic compares them
with. Targets come from the data's per-point instance labels; inference never needs them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

BOX, HARD, SOFT = 0, 1, 2
CLASSES = 3
FIELD_RANGE = 0.3
"""Distances to a class are clipped here (m): past it the rule's neighbourhoods do not reach."""
SCENE_OUTPUTS = CLASSES + 2  # class logits, then the hard and soft distance logits
ITEM_OUTPUTS = 2  # hard, stackable


def point_classes(instance: np.ndarray, hard: Sequence[bool]) -> np.ndarray:
    """Each scene point's class (int8, like ``instance``): BOX for the floor and walls (instance < 0),
    HARD or SOFT for a point of item ``instance`` by its ``hard`` flag (items in scene order)."""
    instance = np.asarray(instance)
    flags = np.asarray(hard, dtype=bool)
    if len(flags) and int(instance.max(initial=-1)) >= len(flags):
        raise ValueError(f"instance {int(instance.max())} but the scene has {len(flags)} items")
    out = np.full(instance.shape, BOX, np.int8)
    on_item = instance >= 0
    out[on_item] = np.where(flags[instance[on_item]], HARD, SOFT)
    return out


def class_distances(centres: torch.Tensor, points: torch.Tensor, classes: torch.Tensor) -> torch.Tensor:
    """(B, S, 2) in [0, 1]: the xy distance from each centre (B, S, 3) to the nearest of the points
    (B, P, 3) of class HARD, then SOFT (``classes`` (B, P)), over FIELD_RANGE and clipped at 1 (also
    where the scene holds no item of that class)."""
    d = torch.cdist(centres[..., :2], points[..., :2])  # (B, S, P)
    out = []
    for cls in (HARD, SOFT):
        far = d.masked_fill((classes != cls).unsqueeze(1), FIELD_RANGE)
        out.append(far.amin(2).clamp(max=FIELD_RANGE) / FIELD_RANGE)
    return torch.stack(out, -1)


class SemanticOutputs(NamedTuple):
    """The auxiliary heads' outputs for one forward pass (training only)."""

    scene: torch.Tensor  # (B, S1, SCENE_OUTPUTS) at the scene backbone's first-level centres
    item: torch.Tensor  # (B, ITEM_OUTPUTS) of the acting item
    centre_idx: torch.Tensor  # (B, S1) the centres' indices in the backbone's input
    centre_xyz: torch.Tensor  # (B, S1, 3)


def scene_head(f1: int, hidden: int = 32) -> nn.Sequential:
    return nn.Sequential(nn.Linear(f1, hidden), nn.ReLU(), nn.Linear(hidden, SCENE_OUTPUTS))


def item_head(fg: int) -> nn.Linear:
    return nn.Linear(fg, ITEM_OUTPUTS)


def semantic_loss(
    out: SemanticOutputs, scene_xyz: torch.Tensor, scene_class: torch.Tensor, acting: torch.Tensor
) -> torch.Tensor:
    """Mean cross-entropy of the centres' classes, plus mean BCE of their (soft) distance targets,
    plus mean BCE of the acting item's labels (``acting`` (B, 2) float: hard, stackable), given the
    backbone's input points (B, P, 3) and their classes (B, P)."""
    centre_class = torch.gather(scene_class, 1, out.centre_idx)
    with torch.no_grad():
        targets = class_distances(out.centre_xyz, scene_xyz, scene_class)
    class_loss = F.cross_entropy(out.scene[..., :CLASSES].reshape(-1, CLASSES), centre_class.reshape(-1))
    field_loss = F.binary_cross_entropy_with_logits(out.scene[..., CLASSES:], targets)
    item_loss = F.binary_cross_entropy_with_logits(out.item, acting)
    return class_loss + field_loss + item_loss
