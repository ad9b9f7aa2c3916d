"""Who decides where an item goes: the models, a random-stable placer and a rule-based oracle.

Every placer drops the item into the PackingSim for real and keeps it where it comes to rest;
``place`` returns a Placement judged the same way for all of them (stability from the trial,
MS/MD with the special case where a soft item rests on a hard stackable one, the data generator's
plausibility rule), so the comparison is fair.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pack_affordance.inference.defaults import DEFAULT_SETTINGS, PlacementSettings
from pack_affordance.inference.heatmap import Heatmap
from pack_affordance.inference.predictor import AffordancePredictor
from pack_cell.judgement import judge_placement
from pack_cell.placement_loop import BoxFull, Verifier, place_item
from pack_cell.sim_cell import SimCell
from pack_msgs_py.payloads import PlacementResult
from pack_sim.assets.catalogue import ItemSpec
from pack_sim.packing_sim import PackingSim, placement_result
from pack_sim.plausibility import Distances, SceneItem
from pack_sim.rule_places import GRID_STEP, rule_places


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
    failure: str = ""  # why a floor clause failed (pack_sim.plausibility.FLOOR_FAILURES)
    heatmap: Heatmap | None = field(default=None, repr=False)
    scene_rgb: np.ndarray | None = field(default=None, repr=False)
    twin: dict = field(default_factory=dict)  # what the twin checked (placers that verify)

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
            "failure": self.failure,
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
        } | ({"twin": self.twin} if self.twin else {})


def scene_items(sim: PackingSim) -> list[SceneItem]:
    return [SceneItem.from_state(s) for s in sim.item_states()]


class Placer(Protocol):
    name: str

    def begin(self, items: Sequence[str]) -> None:
        """The box was just reset with these items (names: what the cell commanded)."""
        ...

    def place(self, sim: PackingSim, item: str, seed: int) -> Placement: ...


class NoRecord:
    """A placer that keeps no record of the box (it reads the simulator, or nothing)."""

    def begin(self, items: Sequence[str]) -> None:
        return None


def _drop(
    placer: str, sim: PackingSim, item: str, x: float, y: float, yaw: float, scene: list[SceneItem], **extra
) -> Placement:
    """Drop for real, keep the item where it comes to rest, judge it like the packer does."""
    trial = sim.place(item, x, y, yaw)
    outcome = placement_result(trial, outside=sim.outside_reason(trial))
    spec = sim.library.spec(item)
    j = judge_placement(spec, (x, y), outcome.to_dict(), scene, sim.world.box)
    return Placement(
        placer,
        item,
        spec.hard,
        (x, y),
        yaw,
        outcome,
        scene,
        j.distances,
        j.plausible,
        j.clause,
        failure=j.failure,
        **extra,
    )


class ModelPlacer(NoRecord):
    """Thesis algorithm 1 through the cell's placement loop: the best point, and with ``retries``
    the next candidates after an unstable drop (as packer_node does)."""

    def __init__(
        self,
        name: str,
        predictor: AffordancePredictor,
        settings: PlacementSettings = DEFAULT_SETTINGS,
        retries: int = 0,
    ) -> None:
        self.name, self.predictor, self.settings, self.retries = name, predictor, settings, retries

    def place(self, sim: PackingSim, item: str, seed: int) -> Placement:
        return self.place_with(sim, SimCell(sim, self.predictor, self.settings), item, seed)

    def place_with(
        self, sim: PackingSim, cell: SimCell, item: str, seed: int, verifier: Verifier | None = None
    ) -> Placement:
        """Algorithm 1 through ``cell`` (with a verifier: the twin checks first)."""
        scene = scene_items(sim)
        try:
            step = place_item(cell, 0, item, retries=self.retries, seed=seed, verifier=verifier)
        except BoxFull as full:  # it came to rest outside the box and was taken out: a failure
            assert full.result is not None and full.aimed is not None
            spec, a = sim.library.spec(item), full.aimed
            j = judge_placement(spec, (a.x, a.y), full.result.to_dict(), scene, sim.world.box)
            return Placement(
                self.name,
                item,
                spec.hard,
                (a.x, a.y),
                a.yaw,
                full.result,
                scene,
                j.distances,
                j.plausible,
                j.clause,
                trials=0,
                failure=j.failure,
            )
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
            failure=j.failure,
            heatmap=step.prediction.heatmap,
            scene_rgb=step.prediction.scene_rgb,
        )


class RandomStablePlacer(NoRecord):
    """Random positions and yaws until a simulated drop is stable (at most ``max_tries``): what
    stability alone buys, with no notion of the items' classes."""

    name = "random_stable"

    def __init__(self, max_tries: int = 50, yaws: tuple[float, ...] = DEFAULT_SETTINGS.yaws) -> None:
        self.max_tries, self.yaws = max_tries, yaws

    def place(self, sim: PackingSim, item: str, seed: int) -> Placement:
        rng = np.random.default_rng(seed)
        box, scene = sim.world.box, scene_items(sim)
        for tries in range(1, self.max_tries + 1):
            x, y = rng.uniform(-box.half_x, box.half_x), rng.uniform(-box.half_y, box.half_y)
            yaw = float(rng.choice(self.yaws))
            if sim.trial(item, x, y, yaw).stable or tries == self.max_tries:
                return _drop(self.name, sim, item, float(x), float(y), yaw, scene, trials=tries)
        raise AssertionError("unreachable")


class OraclePlacer(NoRecord):
    """The rule-based oracle with full state, strong enough to be an upper bound: every place the
    rule could accept is a candidate (all four corners, the floor on a 1 cm grid clear of other
    items, the top of every stackable item; each useful yaw), judged first by the rule at its
    expected rest (no simulation), then simulated best first until a drop is stable and
    plausible. Best first: on a stackable item of its kind, then tight beside its own class (small
    MS - MD), a corner, far from the other class. None of up to ``max_trials`` drops working is
    this placer's failure: an order it cannot complete counts as infeasible."""

    name = "oracle"

    def __init__(
        self,
        grid_step: float = GRID_STEP,
        max_trials: int = 40,
        yaws: tuple[float, ...] = DEFAULT_SETTINGS.yaws,
    ) -> None:
        self.grid_step, self.max_trials, self.yaws = grid_step, max_trials, yaws

    def place(self, sim: PackingSim, item: str, seed: int) -> Placement:
        box, scene, spec = sim.world.box, scene_items(sim), sim.library.spec(item)
        ranked = rule_places(sim.world, spec, scene, self.yaws, self.grid_step)
        tries = 0
        fallback: tuple[float, float, float] | None = None
        for place in ranked[: self.max_trials]:
            x, y, yaw = place.x, place.y, place.yaw
            tries += 1
            outcome = sim.trial(item, x, y, yaw)
            result = placement_result(outcome, outside=sim.outside_reason(outcome))
            j = judge_placement(spec, (x, y), result.to_dict(), scene, box)
            if outcome.stable and j.plausible:
                return _drop(self.name, sim, item, x, y, yaw, scene, trials=tries)
            if fallback is None and outcome.stable and not result.outside:
                fallback = (x, y, yaw)
        if fallback is None:  # nothing the rule accepts fits: the first stable place on a coarse grid
            fallback = self._any_stable(sim, item, spec)
        x, y, yaw = fallback
        return _drop(self.name, sim, item, x, y, yaw, scene, trials=tries + 1)

    @staticmethod
    def _any_stable(sim: PackingSim, item: str, spec: ItemSpec) -> tuple[float, float, float]:
        box = sim.world.box
        r = max(spec.size[:2]) / 2 + 0.003
        for x in np.linspace(-box.half_x + r, box.half_x - r, 5):
            for y in np.linspace(-box.half_y + r, box.half_y - r, 5):
                if sim.trial(item, float(x), float(y), 0.0).stable:
                    return float(x), float(y), 0.0
        return 0.0, 0.0, 0.0
