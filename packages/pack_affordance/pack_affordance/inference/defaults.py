"""The scoring defaults, written once: what the shipped models were checked with.

The affordance node's parameter table, ``ScoringConfig``, the heatmap's top k, the in-process cell
(``pack_cell.sim_cell.SimCell``) and the evaluation all read these. The cell config
(``pack_cell/config/cell.yaml``, ``nodes: affordance_node:``) may override them; the bring-ups pass
the overrides to the node and ``pack_cell.config.CellConfig.placement_settings`` hands the same
values to the in-process cell, so the node and the evaluation never drift apart.
No torch here: the packer process reads these too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from pack_msgs_py import sensing

YAWS_DEG = (0.0, 90.0)
"""Item yaws scored (degrees); each scene point keeps its best."""
TOP_K = 5
"""Distinct placements proposed, best first (the retries take the next ones after an unstable drop;
the cell's twin picks its own, more widely spaced, from the heatmap: pack_cell.verification)."""
MIN_DISTANCE = 0.03
"""m in xy between two of the top k placements."""
SCENE_POINTS = sensing.SCENE_POINTS
"""Scene points scored (larger clouds are subsampled, seeded; 0 = all): the whole cloud the cell
senses (pack_msgs_py.sensing)."""
ITEM_POINTS = sensing.ITEM_POINTS
"""Item points used (larger clouds are subsampled, seeded; 0 = all): the whole item cloud."""
KEEP_INSIDE_WALLS = True
"""Score 0 where the item's footprint would cross the box's inner walls."""
WALL_MARGIN = 0.005
"""m the footprint keeps from the inner walls (``box_fit``): the wall's thickness. The item cloud's
extent falls a little short of the mesh: of the shipped model's 11 unstable placements over the
200 in-distribution rates scenes, 2 were aimed within 1 mm of a wall by the cloud's extent and past
it by the item's."""
BOX_TURNS = 1
"""1 = off; 2 (4: square box) = scores averaged over the box's half (quarter) turns."""


@dataclass(frozen=True)
class PlacementSettings:
    """What the cell's placement loop asks of the scorer: the subset of the affordance node's
    parameters (same names) that decides the candidates, for the in-process cell. (The box's
    turns are the predictor's own setting, as the node's ``box_turns``.)"""

    yaws_deg: tuple[float, ...] = YAWS_DEG
    k: int = TOP_K
    min_distance: float = MIN_DISTANCE
    item_points: int = ITEM_POINTS
    keep_inside_walls: bool = KEEP_INSIDE_WALLS
    wall_margin: float = WALL_MARGIN

    def __post_init__(self) -> None:
        if not self.yaws_deg or not all(math.isfinite(y) for y in self.yaws_deg):
            raise ValueError(f"yaws_deg must be one or more finite angles, got {self.yaws_deg}")
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")
        if not (math.isfinite(self.min_distance) and self.min_distance >= 0.0):
            raise ValueError(f"min_distance must be a finite distance >= 0 m, got {self.min_distance}")

    @property
    def yaws(self) -> tuple[float, ...]:
        """The yaws in radians."""
        return tuple(math.radians(y) for y in self.yaws_deg)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> PlacementSettings:
        """From node parameter values (other keys are ignored: they are not the loop's)."""
        names = {f.name for f in fields(cls)}
        given = {k: v for k, v in values.items() if k in names}
        if "yaws_deg" in given:
            given["yaws_deg"] = tuple(float(y) for y in given["yaws_deg"])
        return cls(**given)


DEFAULT_SETTINGS = PlacementSettings()
"""The node's defaults as PlacementSettings (a cell config without overrides)."""
