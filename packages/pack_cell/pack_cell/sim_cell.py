"""The placement loop's client for an in-process cell: a PackingSim and an AffordancePredictor.

What the evaluation, the tests and scripts pack with; the packer node is the same client over the
cell's topics. Predictions are seeded (the scene observation and the network's sampling).
"""

from __future__ import annotations

import time
from dataclasses import replace

from pack_affordance.inference.defaults import DEFAULT_SETTINGS, PlacementSettings
from pack_affordance.inference.predictor import AffordancePredictor
from pack_cell.placement_loop import Prediction
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.payloads import PlacementCommand, PlacementResult
from pack_sim.assets.catalogue import ItemSpec
from pack_sim.packing_sim import PackingSim, placement_result
from pack_sim.plausibility import SceneItem


class SimCell:
    """CellClient over an in-process simulator and model, scoring as the affordance node does with
    the same settings (``pack_cell.config.CellConfig.placement_settings``: the node's defaults and
    the cell config's overrides)."""

    def __init__(
        self,
        sim: PackingSim,
        predictor: AffordancePredictor,
        settings: PlacementSettings = DEFAULT_SETTINGS,
    ) -> None:
        self.sim, self.predictor, self.settings = sim, predictor, settings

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
        item = self.sim.item_cloud(name, self.settings.item_points)
        present_s = time.perf_counter() - t
        t = time.perf_counter()
        s = self.settings
        heatmap = self.predictor.predict(
            cloud.xyz,
            cloud.rgb,
            item.xyz,
            item.rgb,
            s.yaws,
            seed=seed,
            box=self.box if s.keep_inside_walls else None,
            wall_margin=s.wall_margin,
        )
        candidates = heatmap.candidates(s.k, s.min_distance)
        return Prediction(
            candidates,
            time.perf_counter() - t,
            present_s,
            str(self.predictor.path),
            heatmap,
            cloud.rgb,
            cloud.xyz,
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
