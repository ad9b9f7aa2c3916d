"""The plausibility rule on hand-made scenes, one test per clause of thesis 2.2-2.3."""

from __future__ import annotations

import pytest

from pack_msgs_py.box import BoxSpec
from pack_sim.assets.catalogue import get_item
from pack_sim.plausibility import ActingItem, SceneItem, expected_rest, is_plausible, rule_at_rest


def acting(name: str) -> ActingItem:
    s = get_item(name)
    return ActingItem(s.name, s.hard, s.stackable, s.size)


def item(name: str, k: int, x: float, y: float, z: float = 0.0) -> SceneItem:
    s = get_item(name)
    return SceneItem(s.name, f"{name}#{k}", s.hard, s.stackable, (x, y, z), s.size)


# --- 1. empty box: the corner -------------------------------------------------------------
def test_first_item_in_an_empty_box_belongs_in_a_corner():
    sugar = acting("sugar_box")  # 89 x 175 footprint
    corner = (0.2 - 0.0445 - 0.005, -(0.2 - 0.0875 - 0.005), 0.0)
    assert is_plausible(sugar, corner, "floor", []).plausible
    assert is_plausible(sugar, corner, "floor", []).clause == "corner"
    assert not is_plausible(sugar, (0.0, 0.0, 0.0), "floor", []).plausible  # centre
    assert not is_plausible(sugar, (0.2 - 0.05, 0.0, 0.0), "floor", []).plausible  # one wall only
    # Turned by 90 degrees the long side lies along x: the same position no longer touches the y wall.
    assert not is_plausible(sugar, corner, "floor", [], yaw=1.5708).plausible


# --- 2. resting on items ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("acting_name", "base_name", "expected"),
    [
        ("sugar_box", "cracker_box", True),  # hard stackable on hard stackable (same class)
        ("sugar_box", "sugar_box", True),  # same item type
        ("pudding_box", "gelatin_box", True),  # soft stackable on soft stackable (same class)
        ("sugar_box", "pudding_box", False),  # hard on soft: nothing rests on soft items
        ("pudding_box", "cracker_box", True),  # soft item on a hard stackable item
        ("apple", "cracker_box", True),  # soft item on a hard stackable item
        ("apple", "pudding_box", False),  # fruit on a soft box: nothing rests on soft items
        ("apple", "orange", False),  # on a soft nonstackable item
        ("sugar_box", "chips_can", False),  # on a nonstackable item
        ("chips_can", "cracker_box", False),  # hard nonstackable on a hard stackable: no clause allows it
        ("bleach_cleanser", "sugar_box", False),
    ],
)
def test_what_may_rest_on_what(acting_name, base_name, expected):
    scene = [item(base_name, 0, -0.1, -0.1)]
    verdict = is_plausible(acting(acting_name), (-0.1, -0.1, 0.06), f"{base_name}#0", scene)
    assert verdict.plausible is expected, verdict.reason
    assert verdict.clause == "on_item"


# --- 3. on the floor, same class present ---------------------------------------------------
def test_on_the_floor_near_its_own_class_and_away_from_the_other():
    scene = [item("chips_can", 0, -0.12, -0.12), item("apple", 1, 0.12, 0.12)]
    near_hard = is_plausible(acting("bleach_cleanser"), (-0.12, -0.03, 0.0), "floor", scene)
    assert near_hard.plausible and near_hard.clause == "near_same"
    assert near_hard.ms < near_hard.md
    near_soft = is_plausible(acting("bleach_cleanser"), (0.12, 0.03, 0.0), "floor", scene)
    assert not near_soft.plausible and near_soft.ms > near_soft.md
    assert near_soft.failure == "closer_to_other" and near_hard.failure == ""
    # The soft item, symmetrically, belongs by the apple.
    assert is_plausible(acting("orange"), (0.04, 0.12, 0.0), "floor", scene).plausible


def test_same_class_but_too_far_is_not_near():
    scene = [item("plum", 0, -0.15, -0.15), item("chips_can", 1, 0.17, 0.17)]
    # MS < MD, but across half the box from the plum: outside the size-scaled neighbourhood.
    verdict = is_plausible(acting("plum"), (0.05, -0.15, 0.0), "floor", scene)
    assert verdict.ms < verdict.md and not verdict.plausible
    assert verdict.failure == "away_from_class"
    assert is_plausible(acting("plum"), (-0.09, -0.15, 0.0), "floor", scene).plausible


# --- 4. on the floor, only the other class present -----------------------------------------
def test_with_only_the_other_class_it_belongs_far_away():
    scene = [item("cracker_box", 0, -0.12, -0.1)]
    far = is_plausible(acting("apple"), (0.16, 0.16, 0.0), "floor", scene)
    assert far.plausible and far.clause == "far_from_other"
    close = is_plausible(acting("apple"), (0.0, -0.05, 0.0), "floor", scene)
    assert not close.plausible and close.failure == "near_other"  # 2 cm of the box
    middle = is_plausible(acting("apple"), (0.03, 0.0, 0.0), "floor", scene)
    assert not middle.plausible and middle.failure == "not_far", middle.reason
    # Soft on top of the hard stackable box is the other plausible option.
    assert is_plausible(acting("apple"), (-0.12, -0.1, 0.06), "cracker_box#0", scene).plausible


# --- 5. supports that are never plausible --------------------------------------------------
@pytest.mark.parametrize("support", ["wall", "ground", "none"])
def test_walls_ground_and_nothing_are_implausible(support):
    verdict = is_plausible(acting("apple"), (0.0, 0.0, 0.3), support, [item("orange", 0, 0.1, 0.1)])
    assert not verdict.plausible and verdict.clause == "support"


# --- the tightened rule ------------------------------------------------------------------------
def test_an_unstable_placement_is_never_plausible():
    corner = (0.2 - 0.0445 - 0.005, -(0.2 - 0.0875 - 0.005), 0.0)
    assert is_plausible(acting("sugar_box"), corner, "floor", []).plausible
    toppled = is_plausible(acting("sugar_box"), corner, "floor", [], stable=False)
    assert not toppled.plausible and toppled.clause == "unstable"


def test_a_hard_item_may_not_touch_a_soft_one_even_nearer_its_own_class():
    # The bottle is by the can (MS 0.075 < MD 0.080), and its end touches the peach beside it.
    scene = [item("chips_can", 0, 0.0, -0.075), item("peach", 1, 0.08, 0.0), item("peach", 2, 0.15, 0.15)]
    touching = is_plausible(acting("bleach_cleanser"), (0.0, 0.0, 0.0), "floor", scene, touching=("peach#1",))
    assert touching.ms < touching.md
    assert not touching.plausible and touching.clause == "contact", touching.reason
    clear = is_plausible(acting("bleach_cleanser"), (-0.09, -0.075, 0.0), "floor", scene)
    assert clear.plausible and clear.clause == "near_same", clear.reason


def test_clearance_counts_every_other_class_item_not_only_the_nearest_centre():
    # The can is by the cracker box (MS 0.12 < MD 0.15), but the banana (190 mm long) ends 17 mm
    # from it: the centres say plausible, the footprints do not.
    scene = [item("cracker_box", 0, -0.12, 0.0), item("peach", 1, 0.0, 0.16)]
    near = is_plausible(acting("chips_can"), (0.0, 0.0, 0.0), "floor", scene + [item("banana", 2, 0.15, 0.0)])
    assert near.ms < near.md and not near.plausible and "from the other class" in near.reason
    assert near.failure == "near_other"
    clear = is_plausible(
        acting("chips_can"), (0.0, 0.0, 0.0), "floor", scene + [item("banana", 2, 0.17, 0.0)]
    )
    assert clear.plausible, clear.reason


def test_soft_on_hard_stackable_is_the_one_allowed_contact_between_classes():
    scene = [item("cracker_box", 0, -0.1, -0.1), item("chips_can", 1, 0.0, -0.1)]
    on_box = is_plausible(acting("apple"), (-0.1, -0.1, 0.06), "cracker_box#0", scene)
    assert on_box.plausible and on_box.clause == "on_item"
    against_can = is_plausible(
        acting("apple"),
        (-0.06, -0.1, 0.06),
        "cracker_box#0",
        scene,
        touching=("cracker_box#0", "chips_can#1"),
    )
    assert not against_can.plausible and against_can.clause == "contact"


def test_support_is_judged_from_every_item_carrying_it():
    scene = [item("cracker_box", 0, -0.1, -0.1), item("orange", 1, 0.0, -0.1)]
    # Most of the weight on the cracker box, an edge on the orange: resting on the orange too.
    leaning = is_plausible(
        acting("sugar_box"),
        (-0.05, -0.1, 0.06),
        "cracker_box#0",
        scene,
        supports=("cracker_box#0", "orange#1"),
    )
    assert not leaning.plausible and leaning.clause == "on_item" and "orange" in leaning.reason
    assert is_plausible(acting("sugar_box"), (-0.1, -0.1, 0.06), "cracker_box#0", scene[:1]).plausible


def test_a_hard_item_may_not_hang_over_a_soft_one():
    # A sugar box on the cracker box, its far end over a plum lying beside the cracker box.
    scene = [item("cracker_box", 0, -0.1, -0.1), item("plum", 1, 0.02, -0.1)]
    over = is_plausible(acting("sugar_box"), (-0.03, -0.1, 0.06), "cracker_box#0", scene, yaw=1.5708)
    assert not over.plausible and over.clause == "overhang", over.reason
    beside = is_plausible(acting("sugar_box"), (-0.1, -0.1, 0.06), "cracker_box#0", scene)
    assert beside.plausible, beside.reason


# --- the rule at an expected rest (dense training targets, no simulation) -------------------
def test_expected_rest_rests_on_the_highest_item_under_the_footprint_or_the_floor():
    box = BoxSpec()
    scene = [item("cracker_box", 0, -0.1, -0.1), item("apple", 1, 0.12, 0.12)]
    top = scene[0].size[2]
    on_box = expected_rest(get_item("sugar_box").size, (-0.1, -0.1), 0.0, scene, box)
    assert on_box.supports == ("cracker_box#0",) and on_box.z == pytest.approx(top)
    assert expected_rest(get_item("sugar_box").size, (0.05, -0.1), 0.0, scene, box).supports == ("floor",)
    # A footprint past the inner wall rests on the wall; one beside the apple touches it.
    assert expected_rest(get_item("sugar_box").size, (0.19, 0.0), 0.0, scene, box).supports == ("wall",)
    beside = expected_rest(
        get_item("apple").size, (0.12 - get_item("apple").size[0] - 0.001, 0.12), 0.0, scene, box
    )
    assert beside.supports == ("floor",) and beside.touching == ("apple#1",)


def test_rule_at_rest_agrees_with_the_rule_on_the_clauses_it_decides():
    sugar = acting("sugar_box")
    corner = (0.2 - 0.0445 - 0.005, -(0.2 - 0.0875 - 0.005))
    assert rule_at_rest(sugar, corner, 0.0, []).clause == "corner"
    assert rule_at_rest(sugar, corner, 0.0, []).plausible
    assert not rule_at_rest(sugar, (0.0, 0.0), 0.0, []).plausible  # the centre of an empty box
    # Reaching into a wall, even beside the corner: on the wall, implausible.
    wall = rule_at_rest(sugar, (corner[0] + 0.006, corner[1]), 0.0, [])
    assert not wall.plausible and wall.clause == "support"
    scene = [item("cracker_box", 0, -0.1, -0.1), item("apple", 1, 0.12, 0.12)]
    assert rule_at_rest(sugar, (-0.1, -0.1), 0.0, scene).clause == "on_item"
    assert rule_at_rest(sugar, (-0.1, -0.1), 0.0, scene).plausible  # hard stackable on its class
    assert not rule_at_rest(acting("chips_can"), (-0.1, -0.1), 0.0, scene).plausible  # nonstackable on it
    apple = get_item("apple").size
    touching = rule_at_rest(sugar, (0.12 - apple[0] / 2 - 0.0445 - 0.001, 0.1), 0.0, scene)
    assert not touching.plausible and touching.clause == "contact"


def test_nearest_gap_is_the_smallest_gap_of_all() -> None:
    """The pruned search (nearest footprint circle first) returns exactly what measuring every item
    returns, on 2000 random footprints against up to 7 items each."""
    import math

    import numpy as np

    from pack_sim.geometry import footprint_corners, footprint_gap, footprint_radius
    from pack_sim.plausibility import SceneItem, nearest_gap

    rng = np.random.default_rng(0)
    for _ in range(2000):
        others = [
            SceneItem(
                "x",
                f"x{k}",
                True,
                True,
                (float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-0.2, 0.2)), 0.0),
                tuple(float(v) for v in rng.uniform(0.03, 0.2, 3)),
                float(rng.uniform(0, math.pi)),
            )
            for k in range(int(rng.integers(0, 8)))
        ]
        xy, size, yaw = rng.uniform(-0.2, 0.2, 2), rng.uniform(0.03, 0.2, 3), float(rng.uniform(0, math.pi))
        here = footprint_corners(xy, size, yaw)
        every = min((footprint_gap(here, s.corners) for s in others), default=math.inf)
        assert nearest_gap(here, xy, footprint_radius(size), others) == every
