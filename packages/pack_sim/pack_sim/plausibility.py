"""The semantic plausibility rule: is where an item came to rest a sensible place for it?

This is the thesis's packing semantics (sections 2.2-2.3) as one function, used to label the
developed model's training data and by the evaluation. It judges the rest position of the acting
item, given what it rests on and the items already in the box (with their hard/soft and
stackable/nonstackable labels):

1. Empty box: the first item belongs in a corner (its footprint touching two walls).
2. On an item: nothing rests on a nonstackable item; a stackable item may rest on a stackable
   item of its own class or type (soft boxes stack on soft boxes: table 2.1 labels them
   stackable, and this specific clause takes precedence); otherwise nothing rests on a soft item;
   a soft item may rest on a hard stackable item; anything else on an item is implausible.
3. On the floor, with items of its own class in the box: plausible when the nearest same-class
   centre is nearer than the nearest other-class centre (MS < MD, thesis eq. 3.3) and within a
   neighbourhood scaled by the two items' sizes.
4. On the floor, with only other-class items in the box: plausible when it is far from them, near
   the largest distance achievable in this box.
5. Resting on a wall rim, outside the box, or on nothing: implausible.

Distances are between xy centres in the box frame, as in the thesis's MS/MD metric.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pack_msgs_py.box import BoxSpec
from pack_msgs_py.poses import wxyz_to_yaw
from pack_sim.geometry import footprint_radius, in_corner


@dataclass(frozen=True)
class SceneItem:
    """An item in the box as the rule sees it: labels, bottom-centre position, size, yaw."""

    name: str
    instance: str
    hard: bool
    stackable: bool
    position: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    @classmethod
    def from_state(cls, state: dict) -> SceneItem:
        """From a PackingWorld.item_states() entry."""
        return cls(
            state["name"],
            state["instance"],
            bool(state["hard"]),
            bool(state["stackable"]),
            tuple(state["position"]),
            tuple(state["size"]),
            wxyz_to_yaw(state.get("quaternion_wxyz", (1.0, 0.0, 0.0, 0.0))),
        )

    @property
    def footprint_radius(self) -> float:
        return footprint_radius(self.size)


@dataclass(frozen=True)
class ActingItem:
    name: str
    hard: bool
    stackable: bool
    size: tuple[float, float, float]

    @property
    def footprint_radius(self) -> float:
        return footprint_radius(self.size)


@dataclass(frozen=True)
class RuleConfig:
    """Tolerances of the rule (metres)."""

    corner_tolerance: float = 0.03  # footprint within this of both walls counts as in the corner
    neighbourhood_slack: float = 0.06  # same-class neighbour: centres within r_a + r_b + slack
    far_fraction: float = 0.75  # only other class present: at least this fraction of the best distance
    grid_step: float = 0.01


@dataclass(frozen=True)
class Verdict:
    plausible: bool
    clause: str  # which clause decided: corner | on_item | near_same | far_from_other | support
    reason: str
    ms: float = float("nan")  # min xy distance to same-class centres
    md: float = float("nan")  # min xy distance to other-class centres


@dataclass(frozen=True)
class Distances:
    """MS / MD of one position (thesis eq. 3.1-3.2); None ('n.a.') where the box holds no such item."""

    ms: float | None
    md: float | None
    special_case: bool = False  # hard stackable items counted as the soft acting item's class

    @property
    def ms_lt_md(self) -> bool | None:
        """MS < MD (thesis eq. 3.3); None where one class is absent."""
        return None if self.ms is None or self.md is None else self.ms < self.md


def nearest_of_each_class(
    xy: Sequence[float], hard: bool, scene: Sequence[SceneItem], special_case: bool = False
) -> tuple[SceneItem | None, SceneItem | None, bool]:
    """(nearest same-class item, nearest other-class item, special case applied) for a position.

    ``special_case`` is thesis 3.3: a soft item may go on hard stackable items, so for a soft
    acting item those count as its own class (with only stackable hard items in the box, the
    thesis counts "all scene objects as the same class", and MD becomes n.a.).
    """
    p = np.asarray(xy[:2], dtype=float)
    special = special_case and not hard and any(s.hard and s.stackable for s in scene)

    def same_class(s: SceneItem) -> bool:
        return s.hard == hard or (special and s.hard and s.stackable)

    def nearest(items: list[SceneItem]) -> SceneItem | None:
        return min(items, key=lambda s: float(np.linalg.norm(p - np.asarray(s.position[:2]))), default=None)

    same = nearest([s for s in scene if same_class(s)])
    other = nearest([s for s in scene if not same_class(s)])
    return same, other, special


def ms_md(
    xy: Sequence[float], hard: bool, scene: Sequence[SceneItem], special_case: bool = False
) -> Distances:
    """MS / MD: the xy distance from a position to the nearest centre of a scene item of the same /
    the other hard-soft class (thesis eq. 3.1-3.2); None where the box holds no item of that class.

    The one implementation of the metric: the rule (strict classes), the packer and the
    evaluation (``special_case=True``, see ``nearest_of_each_class``) all call it.
    """
    same, other, special = nearest_of_each_class(xy, hard, scene, special_case)

    def dist(s: SceneItem | None) -> float | None:
        return (
            None
            if s is None
            else float(np.linalg.norm(np.asarray(xy[:2], float) - np.asarray(s.position[:2])))
        )

    return Distances(dist(same), dist(other), special)


def best_far_distance(acting: ActingItem, others: np.ndarray, box: BoxSpec, step: float) -> float:
    """Largest min-distance to `others` (xy centres) over floor positions where the item fits."""
    r = acting.footprint_radius * 0.7  # between inscribed and circumscribed, yaw-agnostic
    xs = np.arange(-box.half_x + r, box.half_x - r + 1e-9, step)
    ys = np.arange(-box.half_y + r, box.half_y - r + 1e-9, step)
    if len(xs) == 0 or len(ys) == 0:
        return 0.0
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx.ravel(), gy.ravel()], 1)
    return float(np.linalg.norm(grid[:, None] - others[None], axis=2).min(1).max())


def is_plausible(
    acting: ActingItem,
    rest_position: Sequence[float],
    support: str,
    scene: Sequence[SceneItem],
    box: BoxSpec | None = None,
    yaw: float = 0.0,
    config: RuleConfig | None = None,
) -> Verdict:
    """Judge the acting item's rest position (bottom centre, box frame) by the packing semantics.

    `support` is what the item rests on: 'floor', an instance name from `scene`, or 'wall' /
    'ground' / 'none'. `scene` holds the items in the box other than the acting item.
    """
    box = box or BoxSpec()
    cfg = config or RuleConfig()
    xy = np.asarray(rest_position[:2], dtype=float)
    by_instance = {s.instance: s for s in scene}
    if support in by_instance:
        base = by_instance[support]
        if not base.stackable:
            return Verdict(False, "on_item", f"rests on nonstackable {base.name}")
        if acting.stackable and (acting.hard == base.hard or acting.name == base.name):
            return Verdict(True, "on_item", f"stackable on stackable {base.name} of its class")
        if not base.hard:
            return Verdict(False, "on_item", f"rests on soft {base.name}")
        if not acting.hard:
            return Verdict(True, "on_item", f"soft item on hard stackable {base.name}")
        return Verdict(False, "on_item", f"{acting.name} does not belong on {base.name}")
    if support != "floor":
        return Verdict(False, "support", f"rests on {support!r}, not the floor or an item")
    if not scene:
        ok = in_corner(xy, acting.size, yaw, box, cfg.corner_tolerance)
        return Verdict(ok, "corner", "first item in a corner" if ok else "first item not in a corner")
    centres = np.array([s.position[:2] for s in scene], dtype=float)
    same = np.array([s.hard == acting.hard for s in scene])
    dist = np.linalg.norm(centres - xy, axis=1)
    d = ms_md(xy, acting.hard, scene)
    ms, md = (math.inf if v is None else v for v in (d.ms, d.md))
    if same.any():
        nearest = scene[int(np.flatnonzero(same)[np.argmin(dist[same])])]
        reach = acting.footprint_radius + nearest.footprint_radius + cfg.neighbourhood_slack
        if ms >= md:
            return Verdict(
                False, "near_same", f"closer to the other class (MS {ms:.3f} >= MD {md:.3f})", ms, md
            )
        if ms > reach:
            return Verdict(False, "near_same", f"too far from its class (MS {ms:.3f} > {reach:.3f})", ms, md)
        return Verdict(True, "near_same", f"next to its class (MS {ms:.3f} < MD {md:.3f})", ms, md)
    best = best_far_distance(acting, centres, box, cfg.grid_step)
    ok = md >= cfg.far_fraction * best
    return Verdict(
        ok,
        "far_from_other",
        f"{'far from' if ok else 'too close to'} the other class (MD {md:.3f}, best {best:.3f})",
        ms,
        md,
    )
