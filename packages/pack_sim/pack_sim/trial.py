"""Placement trials: drop an item straight down at (x, y) and report whether it came to rest stably.

A trial spawns the item in its canonical resting orientation (plus a yaw) with its bottom a small gap
above the highest surface under its footprint, lets it fall, simulates until it rests (bounded time)
and restores the world exactly afterwards, so trials on one scene are independent of each other.
The raw outcome (rest pose, drift, support, rotation change) is kept so labels can be recomputed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pack_msgs_py.poses import quaternion_angle_deg
from pack_sim.world import PackingWorld


@dataclass(frozen=True)
class TrialConfig:
    """Bounds of one trial: spawn gap, simulated time, rest and stability thresholds."""

    gap: float = 0.005  # spawn clearance above the highest surface under the footprint (m)
    max_time: float = 2.0  # simulated seconds before giving up on rest
    hold_time: float = 0.15  # rest: the item moves less than rest_move / rest_turn_deg over this window
    rest_move: float = 0.001  # m
    rest_turn_deg: float = 0.5
    max_rotation_deg: float = 10.0  # stable: orientation change below this
    penetration_tol: float = 0.002  # a contact deeper than this at the first step = start in penetration


@dataclass(frozen=True)
class TrialOutcome:
    """What happened in one placement trial (positions in the box frame, quaternions w, x, y, z)."""

    item: str
    x: float
    y: float
    yaw: float
    spawn_z: float
    stable: bool
    at_rest: bool
    inside_box: bool
    start_penetration: bool
    final_position: tuple[float, float, float]
    final_quaternion_wxyz: tuple[float, float, float, float]
    drift_xy: float
    rotation_change_deg: float
    support: str  # 'floor', 'wall', 'ground', an item instance, or 'none'
    contacts: tuple[str, ...]
    sim_time: float
    supports: tuple[str, ...] = ()  # every partner carrying part of its weight, most first
    touching: tuple[str, ...] = ()  # every partner it touches

    def to_dict(self) -> dict:
        return asdict(self)


def main_support(contacts: dict[str, dict[str, float]], item_bottom_z: float, item_height: float) -> str:
    """The partner carrying the item: most impulse among contacts in the item's lower part."""
    best, best_imp = "none", 0.0
    for name, rec in contacts.items():
        if rec["impulse"] <= 1e-9 or not np.isfinite(rec["mean_z"]):
            continue
        if rec["mean_z"] > item_bottom_z + 0.5 * item_height:
            continue  # touching from the side or above does not hold the item up
        if rec["impulse"] > best_imp:
            best, best_imp = name, rec["impulse"]
    return best


SUPPORT_SHARE = 0.1
"""A partner supports the item when it takes at least this share of the vertical impulse."""

TOUCH_SEPARATION = 0.001
"""A partner closer than this (m), or pushing at all, touches the item."""


def supporting_partners(contacts: dict[str, dict[str, float]]) -> tuple[str, ...]:
    """Every partner carrying part of the item's weight (its share of the vertical impulse at least
    SUPPORT_SHARE), most first: a box leaning on two items is carried by both."""
    lift = {name: rec.get("lift", 0.0) for name, rec in contacts.items()}
    total = sum(lift.values())
    if total <= 1e-12:
        return ()
    return tuple(sorted((n for n, v in lift.items() if v >= SUPPORT_SHARE * total), key=lambda n: -lift[n]))


def touching_partners(contacts: dict[str, dict[str, float]]) -> tuple[str, ...]:
    """Every partner in contact (pushing, or within TOUCH_SEPARATION), sorted."""
    return tuple(
        sorted(
            n
            for n, rec in contacts.items()
            if rec["impulse"] > 1e-9 or rec["min_separation"] <= TOUCH_SEPARATION
        )
    )


def run_trial(
    world: PackingWorld,
    item: str,
    x: float,
    y: float,
    yaw: float = 0.0,
    config: TrialConfig | None = None,
    keep: bool = False,
) -> TrialOutcome:
    """Drop `item` at (x, y) in the box frame and report the outcome.

    The world is restored to its exact prior state afterwards unless `keep` is set (then the item
    stays where it came to rest, which is how a packer places items one after another).
    """
    cfg = config or TrialConfig()
    spec = world.library.spec(item)
    world.box.check_inside(x, y)
    state = world.save_state()
    surface_z, _below = world.footprint_height(spec.size, x, y, yaw)
    spawn_z = surface_z + cfg.gap
    placed = world.add_item(item, (x, y, spawn_z), yaw)
    q0 = placed.quaternion_wxyz.copy()
    try:
        world.step()
        start_penetration = world.min_separation(placed) < -cfg.penetration_tol
        at_rest, elapsed = world.settle(
            cfg.max_time, cfg.hold_time, cfg.rest_move, cfg.rest_turn_deg, [placed]
        )
        elapsed += world.physics.timestep
        pos = placed.position
        quat = placed.quaternion_wxyz
        rotation = quaternion_angle_deg(q0, quat)
        contacts = world.contacts_with(placed)
        support = main_support(contacts, float(pos[2]), spec.height)
        inside = (
            world.box.contains_xy(pos[0], pos[1])
            and pos[2] > -world.box.floor
            and support not in ("wall", "ground")
        )
        stable = at_rest and inside and not start_penetration and rotation < cfg.max_rotation_deg
        outcome = TrialOutcome(
            item=item,
            x=float(x),
            y=float(y),
            yaw=float(yaw),
            spawn_z=float(spawn_z),
            stable=bool(stable),
            at_rest=bool(at_rest),
            inside_box=bool(inside),
            start_penetration=bool(start_penetration),
            final_position=tuple(float(v) for v in pos),
            final_quaternion_wxyz=tuple(float(v) for v in quat),
            drift_xy=float(np.hypot(pos[0] - x, pos[1] - y)),
            rotation_change_deg=float(rotation),
            support=support,
            contacts=tuple(sorted(contacts)),
            sim_time=float(elapsed),
            supports=supporting_partners(contacts) or (support,),
            touching=touching_partners(contacts),
        )
    finally:
        if not keep:
            world.remove_item(placed.instance)
            world.restore_state(state)
    return outcome
