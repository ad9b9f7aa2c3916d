"""Where a trial drops its item: uniformly over the scene, or at a place the rule could accept.

Uniform drops alone give the rare clauses of the rule (the corner of an empty box, far from the
other class, stacking) tens of positives in a dataset, not thousands. A proposal aims at one such
place, drawn with the rule planner's own geometry (pack_sim.scene_generation.ScenePlanner), and is
snapped to the nearest point of the scene cloud that keeps the footprint inside the walls, because
the network scores cloud points. Each trial stores its proposal kind, so dataset_stats can count
positives per kind and per clause.

Aiming only where the rule accepts teaches where a place is good, not where it stops being good:
with corner drops alone, the model scored an empty box's corner the same from 0 to 6 cm off the
walls (the rule's tolerance is 3 cm) and its first items missed the corner. ``corner_edge`` drops
straddle that tolerance (each wall gap uniform over twice it), so both sides of the edge are labelled.
"""

from __future__ import annotations

import numpy as np

from pack_msgs_py.box import BoxSpec
from pack_sim.assets.catalogue import ItemSpec
from pack_sim.geometry import footprint_half_extents
from pack_sim.plausibility import RuleConfig
from pack_sim.scene_generation import ScenePlanner

PROPOSAL_KINDS = ("uniform", "corner", "corner_edge", "beside_same", "far_from_other", "on_top")

NEIGHBOURHOOD = 0.03
"""beside_same: footprint centres within r_a + r_b + this of a same-class item (m)."""


def applicable_kinds(planner: ScenePlanner, spec: ItemSpec) -> tuple[str, ...]:
    """The proposal kinds that make sense in this box for this item (never 'uniform')."""
    placed = list(planner.world.items.values())
    kinds = ["corner"] if placed else ["corner", "corner_edge"]  # the corner clause: empty boxes only
    if any(p.spec.hard == spec.hard for p in placed):
        kinds.append("beside_same")
    if any(p.spec.hard != spec.hard for p in placed):
        kinds.append("far_from_other")
    if any(p.spec.stackable for p in placed):
        kinds.append("on_top")
    return tuple(kinds)


def propose(
    kind: str, planner: ScenePlanner, spec: ItemSpec, rng: np.random.Generator
) -> tuple[float, float, float] | None:
    """(x, y, yaw) of one drop of the given kind, or None where this box offers no such place."""
    placed = list(planner.world.items.values())
    if kind == "corner":
        _rule, x, y, yaw = planner.corner(spec)
        inward = rng.uniform(0.0, 0.01, 2)  # never into the walls: corner_edge and uniform drops do that
        return float(x - np.sign(x) * inward[0]), float(y - np.sign(y) * inward[1]), yaw
    if kind == "corner_edge":
        return corner_edge(planner, spec, rng)
    if kind == "on_top":
        tops = [p for p in placed if p.spec.stackable]
        if not tops:
            return None
        base = tops[int(rng.integers(len(tops)))]
        jitter = rng.uniform(-0.015, 0.015, 2)
        yaw = planner.yaw_choices(spec)[0]
        x, y = planner.clamp_inside(spec, yaw, np.asarray(base.position[:2]) + jitter)
        return x, y, yaw
    if kind not in ("beside_same", "far_from_other"):
        raise ValueError(f"unknown proposal kind {kind!r}; use one of {', '.join(PROPOSAL_KINDS)}")
    same = [p for p in placed if p.spec.hard == spec.hard]
    other = [p for p in placed if p.spec.hard != spec.hard]
    for yaw in planner.yaw_choices(spec):
        cand = planner.free_positions(spec, yaw)
        if len(cand) == 0:
            continue
        if kind == "beside_same" and same:
            centres = np.array([p.position[:2] for p in same])
            reach = np.array([p.spec.footprint_radius for p in same]) + spec.footprint_radius + NEIGHBOURHOOD
            near = (np.linalg.norm(cand[:, None] - centres[None], axis=2) <= reach[None]).any(1)
            pick = cand[near]
        elif kind == "far_from_other" and other:
            centres = np.array([p.position[:2] for p in other])
            d = np.linalg.norm(cand[:, None] - centres[None], axis=2).min(1)
            pick = cand[d >= np.quantile(d, 0.9)]
        else:
            return None
        if len(pick):
            x, y = pick[int(rng.integers(len(pick)))]
            return float(x), float(y), yaw
    return None


def corner_edge(
    planner: ScenePlanner, spec: ItemSpec, rng: np.random.Generator, tolerance: float | None = None
) -> tuple[float, float, float]:
    """(x, y, yaw) in a random corner with each wall gap of the footprint uniform over [0, 2 x the
    rule's corner tolerance]: about a quarter of these drops are in the corner, the rest just miss."""
    tol = RuleConfig().corner_tolerance if tolerance is None else tolerance
    yaw = planner.yaw_choices(spec)[0]
    hx, hy = footprint_half_extents(spec.size, yaw)
    sx, sy = rng.choice([-1.0, 1.0], 2)
    gx, gy = rng.uniform(0.0, 2 * tol, 2)
    b = planner.world.box
    return float(sx * (b.half_x - hx - gx)), float(sy * (b.half_y - hy - gy)), yaw


WALL_CLEARANCE = 0.002
"""A proposal is snapped to a cloud point that keeps the footprint this far inside the walls (m)."""


def nearest_point(
    xyz: np.ndarray, x: float, y: float, keep_inside: tuple[float, float, BoxSpec] | None = None
) -> int:
    """The scene cloud point nearest in xy to (x, y); among equals the highest (what a drop meets).

    ``keep_inside`` (footprint half extents and the box): only points where the footprint stays
    WALL_CLEARANCE inside the walls, where there are any. With the old outward jitter and the
    snap, 51 % of the variety data's corner drops had their footprint in a wall and three in four
    of those tipped or flipped over; a network trained on them learned to keep off the walls and
    then missed the 3 cm corner on the other side. Uniform drops still teach what a drop into a
    wall does."""
    d = np.hypot(xyz[:, 0] - x, xyz[:, 1] - y)
    if keep_inside is not None:
        hx, hy, box = keep_inside
        ok = (np.abs(xyz[:, 0]) <= box.half_x - hx - WALL_CLEARANCE) & (
            np.abs(xyz[:, 1]) <= box.half_y - hy - WALL_CLEARANCE
        )
        if ok.any():
            d = np.where(ok, d, np.inf)
    close = np.flatnonzero(d <= d.min() + 1e-4)
    return int(close[np.argmax(xyz[close, 2])])
