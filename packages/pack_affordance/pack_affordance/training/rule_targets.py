"""Dense plausibility targets: the rule's verdict at many points of a training scene, not only where
the simulator dropped the item.

A trial says at one point whether the item stayed put (stability, which needs the simulator) and
whether the rule accepts where it came to rest. The second half needs no simulation where the item
stays put: the rule at its expected rest (``pack_sim.plausibility.rule_at_rest``) agrees with the
simulated verdict on 97 % of stable trials. So a factored model's plausibility logit learns from
``rule_points`` scene points per scene and batch (half anywhere in the cloud, half near the scene's
drop aims, where the proposals put the places the rule can accept), and its stability logit from
every trial: the sparse, expensive labels are spent on what only the simulator knows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pack_msgs_py.box import DEFAULT_BOX, BoxSpec
from pack_sim.labels import shard_scenes
from pack_sim.plausibility import ActingItem, SceneItem, rule_at_rest

NEAR_AIM = 0.04
"""How far (m, in x and y) from a drop aim the 'near' half of the rule points may lie."""


@dataclass(frozen=True)
class RuleScene:
    """What the rule needs of one training scene: the acting item and the items in the box."""

    acting: ActingItem
    items: tuple[SceneItem, ...]


def rule_scenes_of(arrays: dict[str, np.ndarray]) -> list[RuleScene]:
    """One RuleScene per scene of a shard's arrays."""
    acting, scenes = shard_scenes(arrays)
    return [RuleScene(a, tuple(items)) for a, items in zip(acting, scenes)]


def pick_rule_points(
    xyz: np.ndarray, aims: np.ndarray, allowed: np.ndarray, count: int, rng: np.random.Generator
) -> np.ndarray:
    """``count`` indices into the scene cloud ``xyz`` among the ``allowed`` ones: half uniform, half
    within NEAR_AIM of a random drop aim (``aims``, (T, 2)); uniform where no point is that near."""
    pool = np.flatnonzero(allowed)
    if count <= 0 or len(pool) == 0:
        return np.zeros(0, np.int64)
    near_count = count // 2 if len(aims) else 0
    picks = [rng.choice(pool, size=count - near_count)]
    for aim in aims[rng.integers(len(aims), size=near_count)] if near_count else ():
        close = pool[np.abs(xyz[pool, :2] - aim).max(1) <= NEAR_AIM]
        picks.append(rng.choice(close if len(close) else pool, size=1))
    return np.concatenate(picks).astype(np.int64)


def rule_targets(scene: RuleScene, xy: np.ndarray, yaw: np.ndarray, box: BoxSpec = DEFAULT_BOX) -> np.ndarray:
    """The rule's verdict (bool, (R,)) with the acting item resting at each xy (R, 2) turned by yaw (R,)."""
    return np.array(
        [rule_at_rest(scene.acting, p, float(y), scene.items, box).plausible for p, y in zip(xy, yaw)], bool
    )
