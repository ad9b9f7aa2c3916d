"""Who decides where an item goes: the models, a random-stable placer and a rule-based oracle.

Every placer drops the item into the PackingSim for real and keeps it where it comes to rest;
``place`` returns a Placement judged the same way for all of them (stability from the trial,
MS/MD with the special case, the data generator's plausibility rule), so the comparison is fair.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pack_affordance.inference import AffordancePredictor, Heatmap
from pack_cell.judgement import judge_placement
from pack_cell.placement_loop import place_item
from pack_cell.sim_cell import YAWS, SimCell
from pack_msgs_py.payloads import PlacementResult
from pack_sim.packing_sim import PackingSim, placement_result
from pack_sim.plausibility import Distances, SceneItem


@dataclass
class Placement:
    """One item placed by one placer: where it was aimed, what happened, how it is judged."""

    placer: str
    item: str
    hard: bool
    xy: tuple[float, float]
    yaw: float
    outcome: PlacementResult
    scene_before: list[SceneItem]
    distances: Distances
    plausible: bool
    clause: str
    trials: int = 1  # simulated drops this placer needed to decide (the models need none)
    heatmap: Heatmap | None = field(default=None, repr=False)
    scene_rgb: np.ndarray | None = field(default=None, repr=False)

    @property
    def stable(self) -> bool:
        return bool(self.outcome.stable)

    @property
    def success(self) -> bool:
        """Stable and plausible by the rule: what a packer wants of every placement."""
        return self.stable and self.plausible

    def row(self) -> dict:
        d = self.distances
        return {
            "placer": self.placer,
            "item": self.item,
            "hard": self.hard,
            "x": round(self.xy[0], 4),
            "y": round(self.xy[1], 4),
            "yaw": round(self.yaw, 4),
            "stable": self.stable,
            "plausible": self.plausible,
            "clause": self.clause,
            "ms": d.ms,
            "md": d.md,
            "ms_lt_md": d.ms_lt_md,
            "special_case": d.special_case,
            "support": self.outcome.support,
            "final_position": list(self.outcome.final_position),
            "trials": self.trials,
            "scene": [
                {
                    "name": s.name,
                    "hard": s.hard,
                    "stackable": s.stackable,
                    "position": [round(v, 5) for v in s.position],
                }
                for s in self.scene_before
            ],
        }


def scene_items(sim: PackingSim) -> list[SceneItem]:
    return [SceneItem.from_state(s) for s in sim.item_states()]


class Placer(Protocol):
    name: str

    def place(self, sim: PackingSim, item: str, seed: int) -> Placement: ...


def _drop(
    placer: str, sim: PackingSim, item: str, x: float, y: float, yaw: float, scene: list[SceneItem], **extra
) -> Placement:
    """Drop for real, keep the item where it comes to rest, judge it like the packer does."""
    trial = sim.place(item, x, y, yaw)
    outcome = placement_result(trial, outside=sim.outside_reason(trial))
    spec = sim.library.spec(item)
    j = judge_placement(spec, (x, y), outcome.to_dict(), scene, sim.world.box)
    return Placement(
        placer, item, spec.hard, (x, y), yaw, outcome, scene, j.distances, j.plausible, j.clause, **extra
    )


class ModelPlacer:
    """Thesis algorithm 1 through the cell's placement loop: the best point, no retries."""

    def __init__(self, name: str, predictor: AffordancePredictor, item_points: int = 10000) -> None:
        self.name, self.predictor, self.item_points = name, predictor, item_points

    def place(self, sim: PackingSim, item: str, seed: int) -> Placement:
        cell = SimCell(sim, self.predictor, YAWS, top_k=1, item_points=self.item_points)
        step = place_item(cell, 0, item, retries=0, seed=seed)
        j, a = step.judgement, step.aimed
        return Placement(
            self.name,
            item,
            step.spec.hard,
            (a.x, a.y),
            a.yaw,
            step.result,
            step.scene_before,
            j.distances,
            j.plausible,
            j.clause,
            trials=0,
            heatmap=step.prediction.heatmap,
            scene_rgb=step.prediction.scene_rgb,
        )


class RandomStablePlacer:
    """Random positions and yaws until a simulated drop is stable (at most ``max_tries``): what
    stability alone buys, with no notion of the items' classes."""

    name = "random_stable"

    def __init__(self, max_tries: int = 50) -> None:
        self.max_tries = max_tries

    def place(self, sim: PackingSim, item: str, seed: int) -> Placement:
        rng = np.random.default_rng(seed)
        box, scene = sim.world.box, scene_items(sim)
        for tries in range(1, self.max_tries + 1):
            x, y = rng.uniform(-box.half_x, box.half_x), rng.uniform(-box.half_y, box.half_y)
            yaw = float(rng.choice(YAWS))
            if sim.trial(item, x, y, yaw).stable or tries == self.max_tries:
                return _drop(self.name, sim, item, float(x), float(y), yaw, scene, trials=tries)
        raise AssertionError("unreachable")


class OraclePlacer:
    """The rule-based oracle with full state: simulates drops on a grid over the box floor (both yaws),
    judges each with the data generator's plausibility rule, and takes the stable, plausible one
    that is nearest its own class relative to the other (smallest MS - MD)."""

    name = "oracle"

    def __init__(self, grid: int = 7) -> None:
        self.grid = grid

    def place(self, sim: PackingSim, item: str, seed: int) -> Placement:
        box, scene, spec = sim.world.box, scene_items(sim), sim.library.spec(item)
        # Centres from flush against one wall to flush against the other (corners included), for
        # the item's larger side, so either yaw fits.
        r = max(spec.size[:2]) / 2 + 0.003
        best: tuple[tuple, tuple[float, float, float]] | None = None
        tries = 0
        for x in np.linspace(-box.half_x + r, box.half_x - r, self.grid):
            for y in np.linspace(-box.half_y + r, box.half_y - r, self.grid):
                for yaw in YAWS:
                    tries += 1
                    outcome = sim.trial(item, float(x), float(y), yaw)
                    result = placement_result(outcome, outside=sim.outside_reason(outcome))
                    j = judge_placement(spec, (float(x), float(y)), result.to_dict(), scene, box)
                    margin = (j.distances.ms or 0.0) - (j.distances.md or 0.0)
                    key = (not (outcome.stable and j.plausible), not outcome.stable, margin)
                    if best is None or key < best[0]:
                        best = (key, (float(x), float(y), yaw))
        assert best is not None
        x, y, yaw = best[1]
        return _drop(self.name, sim, item, x, y, yaw, scene, trials=tries)
