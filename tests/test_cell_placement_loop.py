"""The placement loop (thesis algorithm 1) in-process, with real SAPIEN and the shipped model, and the
one judgement the packer node and the evaluation share."""

from __future__ import annotations

import pytest

from pack_affordance.inference.defaults import PlacementSettings
from pack_affordance.inference.predictor import AffordancePredictor
from pack_affordance.network.checkpoint import shipped_checkpoint
from pack_cell.evaluation.placers import ModelPlacer
from pack_cell.judgement import judge_placement
from pack_cell.placement_loop import (
    BOX_FULL,
    PlacementFailed,
    box_full,
    failed_item,
    pack_cell_order,
    pack_order,
    place_item,
)
from pack_cell.sim_cell import SimCell
from pack_msgs_py.payloads import PlacementCommand, PlacementResult
from pack_sim.assets.catalogue import UnknownItemError, get_item
from pack_sim.plausibility import SceneItem


@pytest.fixture(scope="module")
def predictor() -> AffordancePredictor:
    return AffordancePredictor(shipped_checkpoint("developed"))


def test_an_order_is_packed_and_every_item_judged(sim, predictor) -> None:
    sim.reset(21, [], "semantic")
    results = pack_cell_order(
        SimCell(sim, predictor), ["sugar_box", "apple", "chips_can"], retries=1, seed=21
    )
    items = [item for item, _ in results]
    assert [i.item for i in items] == ["sugar_box", "apple", "chips_can"] and all(i.placed for i in items)
    assert len(sim.item_states()) == 3
    first, second, third = items
    assert first.ms is None and first.md is None and first.clause in ("corner", "support", "on_item")
    # apple (soft) with only the sugar box (hard stackable) in the box: on the sugar box thesis
    # 3.3's special case counts it as the apple's class (MS defined, MD n.a.); on the floor it is
    # the other class, as for the rule (MS n.a., MD defined, clause far_from_other)
    if second.clause == "on_item":
        assert second.ms is not None and second.md is None
    else:
        assert second.ms is None and second.md is not None and second.clause == "far_from_other"
    assert third.ms is not None and third.md is not None and third.ms_lt_md == (third.ms < third.md)
    for item, step in results:
        assert step is not None and 1 <= item.attempts <= 2 and 0 <= item.score <= 1
        assert sim.world.box.contains_xy(item.x, item.y)
        assert item.predict_s > 0 and item.total_s >= item.predict_s + item.place_s
        assert step.prediction.heatmap is not None
    with pytest.raises(UnknownItemError, match="durian"):
        pack_cell_order(SimCell(sim, predictor), ["apple", "durian"])
    assert len(sim.item_states()) == 3  # nothing placed before the unknown item was found


def test_the_evaluation_and_the_packer_judge_a_placement_alike(sim, predictor) -> None:
    """The evaluation's model placer and the packer's loop, same scene and seed: same numbers."""
    sim.reset(4, ["sugar_box", "orange", "chips_can"], "semantic")
    placement = ModelPlacer("developed", predictor).place(sim, "peach", seed=4)
    sim.reset(4, ["sugar_box", "orange", "chips_can"], "semantic")  # the same scene again
    item = place_item(SimCell(sim, predictor, PlacementSettings(k=1)), 0, "peach", seed=4).packed_item("o")
    assert (item.x, item.y) == pytest.approx(placement.xy)
    assert (item.ms, item.md) == (placement.distances.ms, placement.distances.md)
    assert (item.plausible, item.clause) == (placement.plausible, placement.clause)


def _result(x: float, y: float, support: str = "floor") -> dict:
    return PlacementResult(
        request_id="r",
        item="apple",
        x=x,
        y=y,
        yaw=0.0,
        stable=True,
        at_rest=True,
        inside_box=True,
        start_penetration=False,
        final_position=(x, y, 0.0),
        final_quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
        drift_xy=0.0,
        rotation_change_deg=0.0,
        support=support,
    ).to_dict()


def test_the_metric_counts_the_classes_as_the_rule_does(sim) -> None:
    """Issue 37: a soft apple on the floor beside the only item, a hard stackable sugar box, read
    "MS 0.100, MD n.a." (the special case counted the box as the apple's class) beside the rule's
    far_from_other, "too close to the other class". The special case (thesis 3.3: "MD is invalid
    because the apple can be placed on top") holds where the apple rests on the box; on the floor
    the box is the other class, for the metric as for the rule. n.a. where a class is absent."""
    sugar = SceneItem("sugar_box", "sugar_box_0", True, True, (0.1, 0.1, 0.0), (0.17, 0.09, 0.04))
    bleach = SceneItem("bleach_cleanser", "b_0", True, False, (-0.1, 0.1, 0.0), (0.1, 0.07, 0.25))
    apple, box = get_item("apple"), sim.world.box
    j = judge_placement(apple, (0.1, 0.0), _result(0.1, 0.0), [sugar], box)
    assert not j.distances.special_case and j.distances.ms is None and j.distances.md == pytest.approx(0.1)
    assert j.clause == "far_from_other" and not j.plausible
    j = judge_placement(apple, (0.1, 0.0), _result(0.1, 0.0), [sugar, bleach], box)
    assert j.distances.ms is None and j.distances.md == pytest.approx(0.1)  # the sugar box, nearer
    on_top = _result(0.1, 0.1, "sugar_box_0")
    j = judge_placement(apple, (0.1, 0.1), on_top, [sugar, bleach], box)
    assert j.distances.special_case and j.distances.ms == pytest.approx(0.0)
    assert j.distances.md == pytest.approx(0.2) and j.distances.ms_lt_md  # bleach: hard, not stackable
    assert j.clause == "on_item" and j.plausible
    j = judge_placement(apple, (0.1, 0.1), on_top, [sugar], box)
    assert j.distances.ms == pytest.approx(0.0) and j.distances.md is None  # all hard stackable: n.a.
    j = judge_placement(get_item("orange"), (-0.1, 0.1), _result(-0.1, 0.1, "b_0"), [sugar, bleach], box)
    assert not j.distances.special_case and not j.plausible  # on the bleach bottle: not stackable
    j = judge_placement(get_item("chips_can"), (0.0, 0.0), _result(0.0, 0.0), [], box)
    assert j.distances.ms is None and j.distances.md is None and j.distances.ms_lt_md is None


class _SilentCell:
    """A cell whose model never answers: the loop must report, not hang or crash."""

    def __init__(self, sim) -> None:
        self.sim = sim

    @property
    def box(self):
        return self.sim.world.box

    def item_spec(self, name):
        return self.sim.library.spec(name)

    def scene_items(self):
        return []

    def predict(self, name, request_id, seed):
        raise PlacementFailed("no prediction")

    def place(self, command: PlacementCommand) -> PlacementResult:
        raise AssertionError("nothing to place without a prediction")


def test_an_item_without_prediction_is_reported_and_the_order_goes_on(sim) -> None:
    cell = _SilentCell(sim)
    results = pack_cell_order(cell, ["apple", "orange"], order_id="quiet")
    assert [(i.item, i.placed, i.error) for i, _ in results] == [
        ("apple", False, "no prediction"),
        ("orange", False, "no prediction"),
    ]
    assert all(step is None for _, step in results)


def test_the_order_loop_stops_records_the_rest_and_resumes() -> None:
    """pack_order's hooks: a stop after an item (the box is full) or before one (the simulator
    restarted) records every later item through not_packed; start resumes mid-order; on_item sees
    every record in order."""
    items = ["a", "b", "c", "d"]
    seen: list[tuple[int, str]] = []
    records, stop = pack_order(
        items,
        lambda i, name: f"placed {name}",
        stop_after=lambda record: "full" if record == "placed b" else "",
        not_packed=lambda i, name, why: f"{name} not packed: {why}",
        on_item=lambda i, record: seen.append((i, record)),
    )
    assert records == ["placed a", "placed b", "c not packed: full", "d not packed: full"] and stop == "full"
    assert [i for i, _ in seen] == [0, 1, 2, 3] and [r for _, r in seen] == records
    restarted = iter(["", "restarted"])
    records, stop = pack_order(
        items,
        lambda i, name: name,
        start=2,
        stop_before=lambda: next(restarted),
        not_packed=lambda i, name, why: f"{i}: {why}",
    )
    assert records == ["c", "3: restarted"] and stop == "restarted"
    assert pack_order(items, lambda i, name: i) == ([0, 1, 2, 3], "")
    with pytest.raises(ValueError, match="not_packed"):
        pack_order(items, lambda i, name: name, stop_after=lambda r: "")


def test_box_full_is_told_from_other_failures(sim) -> None:
    spec = sim.library.spec("apple")
    full = failed_item("o", 0, spec, f"{BOX_FULL}: none of 3 candidate(s) left apple in the box", 1.0)
    assert box_full(full) == "the box is full"
    assert box_full(failed_item("o", 0, spec, "no prediction", 1.0)) == ""
