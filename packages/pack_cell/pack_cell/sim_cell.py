"""The placement loop's client for an in-process cell: a PackingSim and an AffordancePredictor.

What the evaluation, the tests and scripts pack with; the packer node is the same client over the
cell's topics. Predictions are seeded (the scene observation and the network's sampling).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace

from pack_affordance.box_fit import WALL_MARGIN
from pack_affordance.inference import AffordancePredictor
from pack_cell.placement_loop import Prediction
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.payloads import PlacementCommand, PlacementResult
from pack_sim.assets.catalogue import ItemSpec
from pack_sim.packing_sim import PackingSim, placement_result
from pack_sim.plausibility import SceneItem

YAWS = (0.0, math.pi / 2)
"""The item yaws the models score (the affordance node's default, 0 and 90 degrees)."""


class SimCell:
    """CellClient over an in-process simulator and model."""

    def __init__(
        self,
        sim: PackingSim,
        predictor: AffordancePredictor,
        yaws: Sequence[float] = YAWS,
        top_k: int = 5,
        min_distance: float = 0.03,
        item_points: int = 10000,
        keep_inside_walls: bool = True,
        wall_margin: float = WALL_MARGIN,
    ) -> None:
        self.sim, self.predictor = sim, predictor
        self.yaws, self.top_k, self.min_distance = tuple(yaws), top_k, min_distance
        self.item_points = item_points
        self.keep_inside_walls = keep_inside_walls  # as the affordance node's parameters of these names
        self.wall_margin = wall_margin

    @property
    def box(self) -> BoxSpec:
        return self.sim.world.box

    def item_spec(self, name: str) -> ItemSpec:
        return self.sim.library.spec(name)

    def scene_items(self) -> list[SceneItem]:
        return [SceneItem.from_state(s) for s in self.sim.item_states()]

    def predict(self, name: str, request_id: str, seed: int) -> Prediction:
        t = time.perf_counter()
        cloud = self.sim.observe(seed=seed, instances=False).cloud  # xyz and rgb: no segmentation
        item = self.sim.item_cloud(name, self.item_points)
        present_s = time.perf_counter() - t
        t = time.perf_counter()
        box = self.box if self.keep_inside_walls else None
        heatmap = self.predictor.predict(
            cloud.xyz,
            cloud.rgb,
            item.xyz,
            item.rgb,
            self.yaws,
            seed=seed,
            box=box,
            wall_margin=self.wall_margin,
        )
        candidates = heatmap.candidates(self.top_k, self.min_distance)
        return Prediction(
            candidates,
            time.perf_counter() - t,
            present_s,
            str(self.predictor.path),
            heatmap,
            cloud.rgb,
        )

    def place(self, command: PlacementCommand) -> PlacementResult:
        t = time.perf_counter()
        outcome = self.sim.place(
            command.item, command.x, command.y, command.yaw, keep_if_unstable=command.keep_if_unstable
        )
        return replace(
            placement_result(outcome, command.request_id, outside=self.sim.outside_reason(outcome)),
            kept=self.sim.keeps(outcome, command.keep_if_unstable),
            physics_s=time.perf_counter() - t,
        )
