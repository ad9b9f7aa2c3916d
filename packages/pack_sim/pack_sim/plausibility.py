"""The semantic plausibility rule: is where an item came to rest a sensible place for it?

This is the thesis's packing semantics (sections 2.2-2.3) as one function, used to label the
developed model's training data and by the evaluation. It judges the rest position of the acting
item, given what it rests on and the items already in the box (with their hard/soft and
stackable/nonstackable labels):

0. Stable first: a placement that toppled, kept moving or left the box is never plausible.
1. Empty box: the first item belongs in a corner (its footprint touching two walls).
2. On items: judged against every item that carries part of its weight, not only the strongest
   contact (a box leaning on an orange is on the orange too). Nothing rests on a nonstackable
   item; a stackable item may rest on a stackable item of its own class or type (soft boxes stack
   on soft boxes: table 2.1 labels them stackable, and this specific clause takes precedence);
   otherwise nothing rests on a soft item; a soft item may rest on a hard stackable item;
   anything else on an item is implausible.
3. Hard and soft apart: the item may not touch an item of the other class at all (the one
   exception: a soft item resting on a hard stackable one), and a hard item may not hang over a
   soft one.
4. On the floor, with items of its own class in the box: plausible when the nearest same-class
   centre is nearer than the nearest other-class centre (MS < MD, thesis eq. 3.3), within a
   neighbourhood scaled by the two items' sizes, and its footprint keeps a clearance from every
   other-class item.
5. On the floor, with only other-class items in the box: plausible when it is far from them, near
   the largest distance achievable in this box, with the same clearance from each of them.
6. Resting on a wall rim, outside the box, or on nothing: implausible.

MS/MD are between xy centres in the box frame, as in the thesis's metric (eq. 3.1-3.2, unchanged);
the clearance is between footprint rectangles.

The metric's special case (thesis 3.3: "MD is invalid because the apple can be placed on top of
the two hard stackable items", so hard stackable items count as the soft item's class) holds where
its reason does and the rule agrees: for a soft item resting on a hard stackable item (clause 2).
On the floor, the rule keeps a soft item apart from every hard item, stackable or not, and MS / MD
are by the strict classes the rule's clauses 4-5 judge: a soft item on the floor beside a cracker
box is near the other class, not its own (``special_case_applies``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pack_msgs_py.box import DEFAULT_BOX, BoxSpec
from pack_msgs_py.poses import wxyz_to_yaw
from pack_sim.assets.catalogue import family_of
from pack_sim.geometry import footprint_corners, footprint_gap, footprint_radius, in_corner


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

    @cached_property  # an item is judged against hundreds of places per step; it does not change
    def footprint_radius(self) -> float:
        return footprint_radius(self.size)

    @cached_property
    def corners(self) -> np.ndarray:
        """Its footprint rectangle (4, 2) in the box frame (read-only: it is cached)."""
        corners = footprint_corners(self.position, self.size, self.yaw)
        corners.flags.writeable = False
        return corners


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
    other_class_clearance: float = 0.02  # on the floor: footprint gap to every other-class item
    overhang_tolerance: float = 0.01  # a hard item this far below a soft item's top still hangs over it
    grid_step: float = 0.01


CLAUSES = ("unstable", "support", "on_item", "contact", "overhang", "corner", "near_same", "far_from_other")
"""The clauses a verdict can name, in the order the rule tries them."""

FLOOR_FAILURES = {
    "closer_to_other": "nearer the other class than its own (MS >= MD)",
    "away_from_class": "beside nothing of its class (MS past the neighbourhood)",
    "near_other": "within the clearance of an other-class item",
    "not_far": "not far enough from the other class (MD under the fraction of the best)",
}
"""Why a near_same or far_from_other verdict failed (Verdict.failure), for the evaluation report."""


@dataclass(frozen=True)
class Verdict:
    plausible: bool
    clause: str  # which clause decided: one of CLAUSES
    reason: str
    ms: float = float("nan")  # min xy distance to same-class centres
    md: float = float("nan")  # min xy distance to other-class centres
    # why a floor clause failed, one of FLOOR_FAILURES ('' where it passed or another clause
    # decided): "near_same 45" does not say whether the item went to the other class or nowhere
    failure: str = ""


@dataclass(frozen=True)
class Distances:
    """MS / MD of one position (thesis eq. 3.1-3.2); None ('n.a.') where the box holds no such item
    (of the class as counted: with the special case, hard stackable items are the soft item's)."""

    ms: float | None
    md: float | None
    special_case: bool = False  # hard stackable items counted as the soft acting item's class

    @property
    def ms_lt_md(self) -> bool | None:
        """MS < MD (thesis eq. 3.3); None where one class is absent."""
        return None if self.ms is None or self.md is None else self.ms < self.md


def special_case_applies(hard: bool, supports: Sequence[str], scene: Sequence[SceneItem]) -> bool:
    """Whether thesis 3.3's special case holds for an acting item (``hard``) that rests on
    ``supports`` (instance names, 'floor'...): a soft item resting on a hard stackable item of
    ``scene``, where the thesis's reason ("it can be placed on top") holds and the rule allows it.
    A soft item on the floor beside one does not: the rule counts it as the other class there."""
    if hard:
        return False
    by_instance = {s.instance: s for s in scene}
    return any((b := by_instance.get(name)) is not None and b.hard and b.stackable for name in supports)


def nearest_of_each_class(
    xy: Sequence[float], hard: bool, scene: Sequence[SceneItem], special_case: bool = False
) -> tuple[SceneItem | None, SceneItem | None, bool]:
    """(nearest same-class item, nearest other-class item, special case applied) for a position.

    ``special_case`` is thesis 3.3: a soft item may go on hard stackable items, so for a soft
    acting item those count as its own class (with only stackable hard items in the box, the
    thesis counts "all scene objects as the same class", and MD becomes n.a.). Pass it where the
    item rests on one (``special_case_applies``); it applies only to a soft item with a hard
    stackable item in the box.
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
    evaluation (``special_case`` where the item rests on a hard stackable item, see
    ``special_case_applies``) all call it.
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


def nearest_gap(here: np.ndarray, xy: np.ndarray, radius: float, others: Sequence[SceneItem]) -> float:
    """The smallest footprint gap from the footprint ``here`` (centre ``xy``, reach ``radius``) to
    any of ``others`` (inf if none), the same value as measuring every one: nearest bound first,
    an item whose footprint circle is already farther than the best gap found is not measured
    (each footprint lies within its circle). The rule asks it of hundreds of places per step."""
    bounds = sorted(
        (max(0.0, math.dist(xy, s.position[:2]) - radius - s.footprint_radius), k)
        for k, s in enumerate(others)
    )
    best = math.inf
    for bound, k in bounds:
        if bound > best + 1e-9:
            break
        best = min(best, footprint_gap(here, others[k].corners))
    return best


def may_rest_on(acting: ActingItem, base: SceneItem) -> tuple[bool, str]:
    """Clause 2: may the acting item rest on ``base``? (verdict, reason)"""
    if not base.stackable:
        return False, f"rests on nonstackable {base.name}"
    if acting.stackable and (acting.hard == base.hard or family_of(acting.name) == family_of(base.name)):
        return True, f"stackable on stackable {base.name} of its class"
    if not base.hard:
        return False, f"rests on soft {base.name}"
    if not acting.hard:
        return True, f"soft item on hard stackable {base.name}"
    return False, f"{acting.name} does not belong on {base.name}"


def is_plausible(
    acting: ActingItem,
    rest_position: Sequence[float],
    support: str,
    scene: Sequence[SceneItem],
    box: BoxSpec = DEFAULT_BOX,
    yaw: float = 0.0,
    config: RuleConfig | None = None,
    *,
    stable: bool = True,
    supports: Sequence[str] = (),
    touching: Sequence[str] = (),
) -> Verdict:
    """Judge the acting item's rest position (bottom centre, box frame) by the packing semantics.

    `support` is what the item rests on most: 'floor', an instance name from `scene`, or 'wall' /
    'ground' / 'none'; `supports` every partner that carries part of its weight (default: just
    `support`) and `touching` every partner it touches at all. `scene` holds the items in the box
    other than the acting item. An unstable placement is never plausible.
    """
    cfg = config or RuleConfig()
    if not stable:
        return Verdict(False, "unstable", "not stable: a placement must stay where it was put")
    xy = np.asarray(rest_position[:2], dtype=float)
    by_instance = {s.instance: s for s in scene}
    bases = tuple(dict.fromkeys(supports or (support,)))
    unknown = [b for b in bases if b != "floor" and b not in by_instance]
    if unknown:
        return Verdict(False, "support", f"rests on {unknown[0]!r}, not the floor or an item")
    d = ms_md(xy, acting.hard, scene)
    ms, md = (math.inf if v is None else v for v in (d.ms, d.md))
    carried_by = [by_instance[b] for b in bases if b in by_instance]
    on_items = [may_rest_on(acting, base) for base in carried_by]
    bad = [reason for ok, reason in on_items if not ok]
    if bad:
        return Verdict(False, "on_item", bad[0])
    for name in dict.fromkeys(touching):
        other = by_instance.get(name)
        if other is not None and other.hard != acting.hard and other not in carried_by:
            # resting on a hard stackable one (allowed above) is the one hard-soft contact
            return Verdict(False, "contact", f"{acting.name} touches {other.name} of the other class", ms, md)
    here = footprint_corners(xy, acting.size, yaw)
    if acting.hard:
        bottom = float(rest_position[2]) if len(rest_position) > 2 else 0.0
        for s in scene:
            over = bottom >= s.position[2] + s.size[2] - cfg.overhang_tolerance
            if not s.hard and over and footprint_gap(here, s.corners) == 0.0:
                return Verdict(False, "overhang", f"{acting.name} hangs over soft {s.name}", ms, md)
    if carried_by:
        return Verdict(True, "on_item", on_items[0][1])
    if not scene:
        ok = in_corner(xy, acting.size, yaw, box, cfg.corner_tolerance)
        return Verdict(ok, "corner", "first item in a corner" if ok else "first item not in a corner")
    centres = np.array([s.position[:2] for s in scene], dtype=float)
    same = np.array([s.hard == acting.hard for s in scene])
    dist = np.linalg.norm(centres - xy, axis=1)
    gap = nearest_gap(here, xy, acting.footprint_radius, [s for s in scene if s.hard != acting.hard])
    clear = gap >= cfg.other_class_clearance
    if same.any():
        nearest = scene[int(np.flatnonzero(same)[np.argmin(dist[same])])]
        reach = acting.footprint_radius + nearest.footprint_radius + cfg.neighbourhood_slack
        if ms >= md:
            return Verdict(
                False,
                "near_same",
                f"closer to the other class (MS {ms:.3f} >= MD {md:.3f})",
                ms,
                md,
                "closer_to_other",
            )
        if ms > reach:
            reason = f"too far from its class (MS {ms:.3f} > {reach:.3f})"
            return Verdict(False, "near_same", reason, ms, md, "away_from_class")
        if not clear:
            return Verdict(False, "near_same", f"only {gap:.3f} m from the other class", ms, md, "near_other")
        return Verdict(True, "near_same", f"next to its class (MS {ms:.3f} < MD {md:.3f})", ms, md)
    best = best_far_distance(acting, centres, box, cfg.grid_step)
    ok = md >= cfg.far_fraction * best and clear
    return Verdict(
        ok,
        "far_from_other",
        f"{'far from' if ok else 'too close to'} the other class (MD {md:.3f}, best {best:.3f}, "
        f"gap {gap:.3f})",
        ms,
        md,
        "" if ok else ("near_other" if not clear else "not_far"),
    )


CONTACT_GAP = 0.003
"""Footprints closer than this (m) count as touching where no simulation says what touches."""


@dataclass(frozen=True)
class ExpectedRest:
    """Where an item put down at (x, y) would come to rest if it stayed put: on the highest item
    under its footprint, or the floor. ``supports`` every partner carrying it, ``touching`` every
    item its footprint meets."""

    z: float
    supports: tuple[str, ...]
    touching: tuple[str, ...]


def expected_rest(
    size: Sequence[float], xy: Sequence[float], yaw: float, scene: Sequence[SceneItem], box: BoxSpec
) -> ExpectedRest:
    """The rest of an item of ``size`` at ``xy`` (box frame) turned by ``yaw``, from the item
    states alone (footprint rectangles and heights; no simulation, no raycasts). A footprint that
    reaches past the inner walls rests on the wall. Items within 1 cm of the highest top under the
    footprint all carry it."""
    here = footprint_corners(xy, size, yaw)
    if np.abs(here[:, 0]).max() > box.half_x or np.abs(here[:, 1]).max() > box.half_y:
        return ExpectedRest(box.inner_z, ("wall",), ())
    # An item whose centre is farther than both footprint radii and the contact gap can neither
    # carry nor touch it (each footprint lies within its radius): no need to measure its gap.
    reach = footprint_radius(size) + CONTACT_GAP
    gaps = [
        footprint_gap(here, s.corners)
        if math.dist(xy[:2], s.position[:2]) <= reach + s.footprint_radius
        else math.inf
        for s in scene
    ]
    tops = [float(s.position[2] + s.size[2]) for s in scene]
    under = [k for k, g in enumerate(gaps) if g == 0.0]
    if not under:
        z, supports = 0.0, ("floor",)
    else:
        z = max(tops[k] for k in under)
        supports = tuple(scene[k].instance for k in under if tops[k] >= z - 0.01)
    touching = tuple(
        s.instance for s, g, top in zip(scene, gaps, tops) if g < CONTACT_GAP and top > z + 0.005
    )
    return ExpectedRest(z, supports, tuple(dict.fromkeys(supports + touching)) if under else touching)


def rule_at_rest(
    acting: ActingItem,
    xy: Sequence[float],
    yaw: float,
    scene: Sequence[SceneItem],
    box: BoxSpec = DEFAULT_BOX,
    config: RuleConfig | None = None,
) -> Verdict:
    """The rule's verdict on the acting item resting at ``xy`` with ``yaw``, at its expected rest
    (``expected_rest``), assuming it stays there: the plausibility half of a label, for any point
    of a scene without simulating a drop (dense targets for training; stability is the
    simulation's half). A footprint reaching into a wall rests on the wall: implausible. (Judging
    it where the wall would push it agrees with a few more simulated verdicts, the drops that slid
    in, but a model trained so scored the walls as plausible as the corners they lead to and, its
    stability estimate being the weaker half, put a fifth of its items into the walls.)"""
    x, y = float(xy[0]), float(xy[1])
    rest = expected_rest(acting.size, (x, y), yaw, scene, box)
    return is_plausible(
        acting,
        (x, y, rest.z),
        rest.supports[0],
        scene,
        box,
        yaw,
        config,
        supports=rest.supports,
        touching=rest.touching,
    )
