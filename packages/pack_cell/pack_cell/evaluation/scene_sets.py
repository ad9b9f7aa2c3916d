"""The scenes the success rates are measured on: in-distribution, held out, recoloured.

A rate measured on scenes from the generator that trained the model measures memorisation. So
the rates come side by side on three sets, each seeded apart from the training data:

- in_distribution: the variety generator itself (training families and training variants; empty
  boxes, order prefixes and rule scenes at the training shares), on seeds training never used;
- held_out: families and variants (sizes, colours, texture styles) that no training scene holds,
  split off by seed (pack_sim.assets.catalogue.HELD_OUT_FAMILIES, variants.HELD_OUT_VARIANTS);
- recoloured: the fourteen table 2.1 items, each in one solid colour drawn per scene, which finds a
  model that learned colour as a stand-in for the class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pack_sim.assets.catalogue import HELD_OUT_FAMILIES, TRAINING_FAMILIES, TRAINING_ITEMS
from pack_sim.assets.variants import HELD_OUT_VARIANTS, TRAINING_VARIANTS, recoloured_name
from pack_sim.datagen.dataset import DatasetConfig
from pack_sim.datagen.generator import scene_items_for, with_variants

EMPTY_SHARE = 0.1
"""Every order starts with an empty box: the rates scenes hold empty boxes at the training share."""
ORDER_SHARE = 0.3


@dataclass(frozen=True)
class EvalScene:
    """One scene of a set: how it is built, its items and the item to place."""

    kind: str  # empty | order | rule
    items: tuple[str, ...]
    acting: str

    @property
    def mode(self) -> str:
        """The scene mode PackingSim.reset builds it with."""
        return "order" if self.kind == "order" else "semantic"


@dataclass(frozen=True)
class SceneSet:
    name: str
    title: str
    seed_offset: int

    def scene(self, seed: int, index: int) -> EvalScene:
        """Scene ``index`` of the set, from the evaluation seed alone (no training seed stream)."""
        rng = np.random.default_rng([seed, self.seed_offset, index])
        if self.name == "recoloured":
            config = DatasetConfig(
                pool=TRAINING_ITEMS, empty_fraction=EMPTY_SHARE, order_fraction=ORDER_SHARE
            )
            kind, items = scene_items_for(config, rng)
            acting = str(TRAINING_ITEMS[int(rng.integers(len(TRAINING_ITEMS)))])
            names = [*items, acting]
            coloured = [
                recoloured_name(n, "".join(f"{int(c):02x}" for c in rng.integers(0, 256, 3))) for n in names
            ]
            return EvalScene(kind, tuple(coloured[:-1]), coloured[-1])
        families, variants = (
            (TRAINING_FAMILIES, TRAINING_VARIANTS)
            if self.name == "in_distribution"
            else (HELD_OUT_FAMILIES, HELD_OUT_VARIANTS)
        )
        config = DatasetConfig(
            pool=families, variety=True, empty_fraction=EMPTY_SHARE, order_fraction=ORDER_SHARE
        )
        kind, items = scene_items_for(config, rng)
        acting = str(families[int(rng.integers(len(families)))])
        named = with_variants(config, [*items, acting], rng, variants)
        return EvalScene(kind, tuple(named[:-1]), named[-1])


SCENE_SETS = (
    SceneSet("in_distribution", "in distribution (training families and looks, new scenes)", 10_000),
    SceneSet("held_out", "held out (families and looks no training scene holds)", 11_000),
    SceneSet("recoloured", "recoloured (table 2.1 items in one solid colour)", 12_000),
)
