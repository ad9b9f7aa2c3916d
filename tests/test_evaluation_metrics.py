"""Evaluation metrics on hand-made configurations: MS/MD, the special case, n.a., centres, intervals,
the failure summary."""

from __future__ import annotations

import math
from collections import Counter

import pytest

from pack_cell.evaluation.rates import failure_summary
from pack_cell.evaluation.statistics import (
    after_all_ms_md,
    cluster_centres,
    difference_interval,
    mean_interval,
    mean_sd,
    wilson_interval,
)
from pack_sim.plausibility import SceneItem, ms_md, special_case_applies


def item(name: str, hard: bool, x: float, y: float, stackable: bool = False) -> SceneItem:
    return SceneItem(name, f"{name}#0", hard, stackable, (x, y, 0.0), (0.07, 0.07, 0.07))


CHIPS = item("chips_can", True, 0.1, 0.1)
BLEACH = item("bleach_cleanser", True, 0.1, -0.1)
APPLE = item("apple", False, -0.1, 0.1)
SUGAR = item("sugar_box", True, -0.1, -0.1, stackable=True)


def test_ms_and_md_are_nearest_centres_of_each_class() -> None:
    d = ms_md((0.1, 0.0), True, [CHIPS, BLEACH, APPLE])
    assert d.ms == pytest.approx(0.1) and d.md == pytest.approx(math.hypot(0.2, 0.1))
    assert d.ms_lt_md is True and not d.special_case


def test_absent_class_is_not_applicable() -> None:
    d = ms_md((0.0, 0.0), False, [CHIPS, BLEACH])
    assert d.ms is None and d.md == pytest.approx(math.hypot(0.1, 0.1)) and d.ms_lt_md is None
    empty = ms_md((0.0, 0.0), True, [])
    assert empty.ms is None and empty.md is None


def test_soft_item_counts_hard_stackable_items_as_its_own_class() -> None:
    # Thesis 3.3: an apple with a sugar box (hard, stackable) and an apple: all the same class.
    d = ms_md((-0.1, -0.05), False, [SUGAR, APPLE], special_case=True)
    assert d.special_case and d.md is None and d.ms == pytest.approx(0.05)
    # Without the special case (the plausibility rule's strict classes) the sugar box is hard.
    d = ms_md((-0.1, -0.05), False, [SUGAR, APPLE])
    assert not d.special_case and d.md == pytest.approx(0.05) and d.ms == pytest.approx(0.15)
    # A hard non-stackable item stays the other class.
    d = ms_md((-0.1, -0.05), False, [SUGAR, APPLE, CHIPS], special_case=True)
    assert d.special_case and d.ms == pytest.approx(0.05) and d.md == pytest.approx(math.hypot(0.2, 0.15))
    # Hard acting items are not affected by stackability.
    d = ms_md((-0.1, -0.05), True, [SUGAR, APPLE], special_case=True)
    assert not d.special_case and d.ms == pytest.approx(0.05) and d.md == pytest.approx(0.15)


def test_the_special_case_holds_where_a_soft_item_rests_on_a_hard_stackable_item() -> None:
    """Thesis 3.3's reason ("it can be placed on top") and the rule agree there; on the floor beside
    the sugar box, the box is the other class (issue 37: the report read MD n.a. beside the rule's
    "too close to the other class")."""
    assert special_case_applies(False, (SUGAR.instance,), [SUGAR, APPLE])
    assert special_case_applies(False, ("floor", SUGAR.instance), [SUGAR, APPLE])
    assert not special_case_applies(False, ("floor",), [SUGAR, APPLE])
    assert not special_case_applies(False, (CHIPS.instance,), [CHIPS, SUGAR])  # not stackable
    assert not special_case_applies(True, (SUGAR.instance,), [SUGAR])  # a hard item: strict
    on_top = SceneItem("orange", "orange#0", False, False, (-0.1, -0.1, 0.07), (0.07, 0.07, 0.07))
    beside = SceneItem("orange", "orange#1", False, False, (-0.1, 0.0, 0.0), (0.07, 0.07, 0.07))
    top, floor = after_all_ms_md([SUGAR, on_top])[1], after_all_ms_md([SUGAR, beside])[1]
    assert top.special_case and top.ms == pytest.approx(0.0) and top.md is None
    assert not floor.special_case and floor.ms is None and floor.md == pytest.approx(0.1)


def test_after_all_placed_distances_exclude_the_item_itself() -> None:
    rows = after_all_ms_md([CHIPS, BLEACH, APPLE])
    assert rows[0].ms == pytest.approx(0.2) and rows[0].md == pytest.approx(0.2)
    assert rows[2].ms is None and rows[2].md == pytest.approx(0.2)


def test_cluster_centres_and_their_separation() -> None:
    c = cluster_centres([CHIPS, BLEACH, APPLE])
    assert c.hard == pytest.approx((0.1, 0.0)) and c.soft == pytest.approx((-0.1, 0.1))
    assert c.separation == pytest.approx(math.hypot(0.2, 0.1))
    assert cluster_centres([APPLE]).separation is None


def test_mean_and_sd_skip_not_applicable_values() -> None:
    assert mean_sd([0.1, None, 0.3]) == (pytest.approx(0.2), pytest.approx(math.sqrt(0.02)), 2)
    assert mean_sd([None]) == (None, None, 0)
    assert mean_sd([0.4]) == (0.4, None, 1)


def test_wilson_interval_matches_the_textbook_values() -> None:
    low, high = wilson_interval(81, 263)  # Newcombe (1998) example: 0.2553 to 0.3662
    assert low == pytest.approx(0.2553, abs=5e-4) and high == pytest.approx(0.3662, abs=5e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    with pytest.raises(ValueError):
        wilson_interval(3, 0)


def test_wilson_interval_always_holds_the_rate() -> None:
    """0 of 200 once came out with a lower bound a hair above 0 (rounding), and the rates figure's
    error bars then failed on a negative length, at the end of a 45-minute evaluation."""
    for n in range(1, 301):
        for k in range(n + 1):
            low, high = wilson_interval(k, n)
            assert 0.0 <= low <= k / n <= high <= 1.0, (k, n)


def test_difference_interval_matches_newcombe() -> None:
    d, low, high = difference_interval(56, 70, 48, 80)  # Newcombe (1998) method 10: 0.0524 to 0.3339
    assert (
        d == pytest.approx(0.2)
        and low == pytest.approx(0.0524, abs=5e-4)
        and high == pytest.approx(0.3339, abs=5e-4)
    )


def test_mean_interval() -> None:
    m, low, high = mean_interval([2, 4, 6, 8])
    assert m == 5 and low < 5 < high and high - m == pytest.approx(1.96 * math.sqrt(20 / 3) / 2, rel=1e-3)


def test_failure_summary_splits_the_floor_clauses_by_why() -> None:
    by_clause = Counter({"near_same": 5, "unstable": 7})
    by_failure = Counter({("near_same", "closer_to_other"): 2, ("near_same", "away_from_class"): 3})
    assert failure_summary(by_clause, by_failure) == (
        "unstable 7, near_same 5 (away_from_class 3, closer_to_other 2)"
    )
    assert failure_summary(Counter(), Counter()) == "none"


def test_second_item_splits_orders_by_whether_the_first_two_items_share_a_class() -> None:
    from pack_cell.evaluation.orders import second_item

    def run(first_hard: bool, second_hard: bool, ok: list[bool], second_xy=(0.3, 0.4)) -> dict:
        rows = [
            {"hard": first_hard, "x": 0.0, "y": 0.0},
            {"hard": second_hard, "x": second_xy[0], "y": second_xy[1]},
        ]
        return {"rows": rows, "success": ok}

    runs = [
        run(True, True, [True, True], (0.06, 0.08)),  # same class, beside: right, 10 cm
        run(False, False, [True, False], (0.3, 0.4)),  # same class, far: wrong, 50 cm
        run(True, False, [True, True]),  # other class, far: right
        run(True, False, [False, True]),  # the first went wrong: not counted
        {"rows": [{"hard": True, "x": 0.0, "y": 0.0}], "success": [True]},  # one item: not counted
    ]
    s = second_item(runs)
    assert (s["same_class"]["right"]["k"], s["same_class"]["right"]["n"]) == (1, 2)
    assert math.isclose(s["same_class"]["distance_median"], 0.3)
    assert (s["other_class"]["right"]["k"], s["other_class"]["right"]["n"]) == (1, 1)
    assert math.isclose(s["other_class"]["distance_median"], 0.5)
    assert second_item([])["same_class"]["distance_median"] is None
