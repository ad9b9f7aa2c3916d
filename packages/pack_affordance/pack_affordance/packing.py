"""Packing an order with the model (thesis algorithm 1), free of ROS: sense, predict, place, judge.

For each item of the order: observe the scene cloud, take the item's complete cloud, score every
scene point (each yaw), place the item at the best point, and judge the placement: stable or not,
MS/MD (thesis eq. 3.1-3.2) and the plausibility rule of the training data. An unstable placement
may be retried at the next of the top-k distinct positions (the item is taken out again first).
The packer node and the evaluation wrap this loop.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from pack_affordance.inference import AffordancePredictor, Heatmap
from pack_sim.catalogue import ItemSpec
from pack_sim.labels import judge_trial
from pack_sim.packing_sim import PackingSim
from pack_sim.plausibility import ActingItem, SceneItem, class_distances
from pack_sim.trial import TrialOutcome
from pack_sim.world import BoxConfig


def semantic_distances(xy: Sequence[float], hard: bool, scene: Sequence[SceneItem]) -> tuple[float, float]:
    """(MS, MD) of thesis eq. 3.1-3.2 from a position to the scene items; NaN ('n.a.') where the box
    holds no item of that class."""
    ms, md = class_distances(xy, hard, scene)
    return (ms if math.isfinite(ms) else math.nan, md if math.isfinite(md) else math.nan)


@dataclass
class PackStep:
    """One item of an order: where the model sent it, what happened, and how it scores semantically."""

    index: int
    item: str
    hard: bool
    predicted_xyz: tuple[float, float, float]
    yaw: float
    score: float
    attempts: int
    outcome: dict  # TrialOutcome.to_dict() of the final attempt
    ms: float  # predicted position to the nearest same-class centre (NaN: no such item)
    md: float
    plausible: bool  # the data's plausibility rule, on where the item came to rest
    clause: str
    seconds: dict[str, float] = field(default_factory=dict)
    heatmap: Heatmap | None = field(default=None, repr=False)

    @property
    def stable(self) -> bool:
        return bool(self.outcome["stable"])

    @property
    def ms_lt_md(self) -> bool | None:
        """MS < MD (thesis eq. 3.3); None where one class is absent."""
        return None if math.isnan(self.ms) or math.isnan(self.md) else self.ms < self.md

    def to_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "heatmap"}
        d["stable"], d["ms_lt_md"] = self.stable, self.ms_lt_md
        return d


def judge_placement(
    index: int,
    spec: ItemSpec,
    predicted_xyz: Sequence[float],
    yaw: float,
    score: float,
    attempts: int,
    outcome: Mapping[str, Any],
    scene_before: Sequence[SceneItem],
    box: BoxConfig | None = None,
) -> PackStep:
    """Judge one placement: MS/MD of the predicted position against the box before it, and the
    plausibility rule on where the item came to rest (``outcome``: a TrialOutcome or PlacementResult
    as a dict). The in-process Packer and the packer node share this, so both report alike."""
    verdict = judge_trial(
        ActingItem(spec.name, spec.hard, spec.stackable, spec.size),
        outcome["final_position"],
        outcome["final_quaternion_wxyz"],
        outcome["support"],
        scene_before,
        box,
    )
    x, y, z = (float(v) for v in predicted_xyz)
    ms, md = semantic_distances((x, y), spec.hard, scene_before)
    return PackStep(
        index,
        spec.name,
        spec.hard,
        (x, y, z),
        float(yaw),
        float(score),
        int(attempts),
        dict(outcome),
        ms,
        md,
        bool(verdict.plausible),
        verdict.clause,
    )


def clip_to_box(x: float, y: float, box: BoxConfig) -> tuple[float, float]:
    """A scene point may lie on a wall top; the drop position must be inside the inner walls."""
    return float(np.clip(x, -box.half_x, box.half_x)), float(np.clip(y, -box.half_y, box.half_y))


class Packer:
    """Packs orders into a PackingSim's box with an AffordancePredictor."""

    def __init__(
        self,
        sim: PackingSim,
        predictor: AffordancePredictor,
        yaws: Sequence[float] = (0.0, math.pi / 2),
        retries: int = 0,
        min_distance: float = 0.03,
        item_points: int = 10000,
    ):
        self.sim, self.predictor = sim, predictor
        self.yaws, self.retries, self.min_distance = tuple(yaws), retries, min_distance
        self.item_points = item_points

    def place_item(self, index: int, name: str, seed: int = 0) -> PackStep:
        clock: dict[str, float] = {}
        t = time.perf_counter()
        cloud = self.sim.observe(seed=seed).cloud
        item = self.sim.item_cloud(name, self.item_points)
        clock["sense"] = time.perf_counter() - t
        t = time.perf_counter()
        heatmap = self.predictor.predict(cloud.xyz, cloud.rgb, item.xyz, item.rgb, self.yaws, seed=seed)
        clock["predict"] = time.perf_counter() - t
        t = time.perf_counter()
        scene = [SceneItem.from_state(s) for s in self.sim.item_states()]
        candidates = heatmap.top_k(self.retries + 1, self.min_distance)
        box = self.sim.world.box
        outcome: TrialOutcome | None = None
        for attempt, idx in enumerate(candidates, start=1):
            x, y = clip_to_box(float(heatmap.xyz[idx, 0]), float(heatmap.xyz[idx, 1]), box)
            yaw = float(heatmap.yaws[heatmap.yaw_index[idx]])
            last = attempt == len(candidates)
            outcome = self.sim.place(name, x, y, yaw, keep_if_unstable=last)
            if outcome.stable:
                break
        clock["place"] = time.perf_counter() - t
        assert outcome is not None
        z = float(heatmap.xyz[idx, 2])
        step = judge_placement(
            index,
            self.sim.library.spec(name),
            (x, y, z),
            yaw,
            float(heatmap.scores[idx]),
            attempt,
            outcome.to_dict(),
            scene,
            box,
        )
        step.seconds, step.heatmap = clock, heatmap
        return step

    def pack(
        self, order: Sequence[str], seed: int = 0, on_step: Callable[[PackStep], None] | None = None
    ) -> list[PackStep]:
        """Place the items one after another into the current box (call sim.reset first)."""
        steps = []
        for i, name in enumerate(order):
            self.sim.library.spec(name)  # unknown item: fail before placing anything
            step = self.place_item(i, name, seed + i)
            steps.append(step)
            if on_step is not None:
                on_step(step)
        return steps
