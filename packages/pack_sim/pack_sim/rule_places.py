"""Every place the plausibility rule could accept in a world, best first.

Written once for two users: the evaluation's oracle enumerates them in the simulator's world (it
may read the ground truth), and the cell's twin (``pack_cell.verification``) enumerates them in the
world it built from the camera's cloud and the cell's record, when none of the network's candidates
passed its checks. The places: the four corners, the floor on a grid clear of every item, and the
top of every stackable item, at each useful yaw; each judged by the rule at its expected rest (no
simulation), so that only the ones the rule accepts are returned.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pack_msgs_py.box import BoxSpec
from pack_sim.assets.item_spec import ItemSpec
from pack_sim.geometry import footprint_half_extents
from pack_sim.plausibility import ActingItem, SceneItem, Verdict, is_plausible
from pack_sim.scene_generation import ROUND_SHAPES, ScenePlanner
from pack_sim.world import PackingWorld

GRID_STEP = 0.01
"""m between floor places (a multiple of the planner's 5 mm grid)."""
WALL_GAP = 0.004
"""m left between a corner place's footprint and the walls."""


@dataclass(frozen=True)
class RulePlace:
    """A place the rule accepts at its expected rest, with its rank key (smaller is better)."""

    key: tuple[int, float]
    x: float
    y: float
    yaw: float
    clause: str  # the rule's deciding clause there


def preference(v: Verdict, soft_on_hard: bool = False) -> tuple[int, float]:
    """The order among places the rule accepts: stacked on its own class (saves floor), then beside
    its own class, tightest first (MS - MD), then a corner, then far from the other class, farthest
    first; a soft item on a hard stackable one last (thesis 2.2: when it finds no floor space), as
    it takes the top a box could have used."""
    if v.clause == "on_item":
        return (4 if soft_on_hard else 0), 0.0
    if v.clause == "near_same":
        return 1, v.ms - v.md
    if v.clause == "far_from_other":
        return 3, -v.md
    return (2 if v.clause == "corner" else 5), 0.0


def rule_places(
    world: PackingWorld,
    spec: ItemSpec,
    scene: Sequence[SceneItem],
    yaws: Sequence[float],
    grid_step: float = GRID_STEP,
) -> list[RulePlace]:
    """The places in ``world`` (its items are ``scene``) the rule accepts for ``spec``, best first."""
    box = world.box
    planner = ScenePlanner(world, np.random.default_rng(0))
    yaws = (0.0,) if spec.shape in ROUND_SHAPES else tuple(yaws)
    step = max(1, int(round(grid_step / 0.005)))  # the planner's grid is 5 mm
    aims: list[tuple[float, float, float, str, float]] = []  # x, y, z, what is under it, yaw
    for yaw in yaws:
        hx, hy = footprint_half_extents(spec.size, yaw)
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                x, y = sx * (box.half_x - hx - WALL_GAP), sy * (box.half_y - hy - WALL_GAP)
                aims.append((x, y, *world.footprint_height(spec.size, x, y, yaw), yaw))
        free = planner.free_positions(spec, yaw)
        on_grid = np.all(np.isclose(np.round(free / (0.005 * step)) * 0.005 * step, free, atol=1e-6), axis=1)
        aims += [(float(x), float(y), 0.0, "floor", yaw) for x, y in free[on_grid]]
        for base in (s for s in scene if s.stackable):
            x, y = planner.clamp_inside(spec, yaw, np.asarray(base.position[:2]))
            aims.append((x, y, *world.footprint_height(spec.size, x, y, yaw), yaw))
    out = [p for x, y, z, under, yaw in aims if (p := _judged(spec, scene, box, x, y, z, under, yaw))]
    out.sort(key=lambda p: p.key)
    return out


def rule_place(
    world: PackingWorld, spec: ItemSpec, scene: Sequence[SceneItem], x: float, y: float, yaw: float
) -> RulePlace | None:
    """One place judged the same way (at its expected rest in ``world``), None if the rule refuses it."""
    return _judged(spec, scene, world.box, x, y, *world.footprint_height(spec.size, x, y, yaw), yaw)


def _judged(
    spec: ItemSpec,
    scene: Sequence[SceneItem],
    box: BoxSpec,
    x: float,
    y: float,
    z: float,
    under: str,
    yaw: float,
) -> RulePlace | None:
    support = "floor" if under == "floor" or z < 0.003 else under
    acting = ActingItem(spec.name, spec.hard, spec.stackable, spec.size)
    v = is_plausible(acting, (x, y, z), support, scene, box, yaw)
    if not v.plausible:
        return None
    base = next((s for s in scene if s.instance == support), None)
    key = preference(v, base is not None and base.hard != spec.hard)
    return RulePlace(key, float(x), float(y), float(yaw), v.clause)
