"""How a placement is judged, the same for the packer node, the in-process packer and the evaluation.

Two questions about one drop: how it scores on the thesis's metric (MS / MD of the aimed position
against the box before the drop, eq. 3.1-3.2), and whether where the item came to rest is
plausible by the rule that labels the training data. Both count the classes the same way: the
hard/soft labels, and thesis 3.3's special case (hard stackable items count as a soft item's
class) only where the soft item came to rest on a hard stackable item, which the rule allows
(``pack_sim.plausibility.special_case_applies``). So a soft item on the floor with only hard
boxes in the box reads MS n.a., MD to the nearest box, and the rule's far_from_other; it used to
read "MS 0.131, MD n.a." beside the rule's "too close to the other class". ROS- and SAPIEN-free:
the outcome is any mapping with a placement result's fields.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pack_msgs_py.box import BoxSpec
from pack_sim.assets.catalogue import ItemSpec
from pack_sim.labels import judge_trial
from pack_sim.plausibility import ActingItem, Distances, SceneItem, ms_md, special_case_applies


@dataclass(frozen=True)
class Judgement:
    """The verdict on one placement: the thesis metric and the plausibility rule."""

    distances: Distances  # MS / MD of the aimed position (the special case where it rests on one)
    plausible: bool  # the rule, on where the item came to rest
    clause: str  # which clause of the rule decided
    reason: str
    failure: str = ""  # why a floor clause failed (pack_sim.plausibility.FLOOR_FAILURES)


def judge_placement(
    spec: ItemSpec,
    aimed_xy: Sequence[float],
    outcome: Mapping[str, Any],
    scene_before: Sequence[SceneItem],
    box: BoxSpec,
) -> Judgement:
    """Judge one drop. ``outcome`` has ``final_position``, ``final_quaternion_wxyz``, ``support``,
    and where known ``stable``, ``supports`` and ``touching`` (a TrialOutcome or PlacementResult
    as a dict); ``scene_before`` is the box before the drop."""
    verdict = judge_trial(
        ActingItem(spec.name, spec.hard, spec.stackable, spec.size),
        outcome["final_position"],
        outcome["final_quaternion_wxyz"],
        outcome["support"],
        scene_before,
        box,
        stable=bool(outcome.get("stable", True)),
        supports=tuple(outcome.get("supports") or ()),
        touching=tuple(outcome.get("touching") or ()),
    )
    supports = tuple(outcome.get("supports") or ()) or (str(outcome["support"]),)
    special = special_case_applies(spec.hard, supports, scene_before)
    distances = ms_md(aimed_xy, spec.hard, scene_before, special_case=special)
    outside = outcome.get("outside") or ("" if outcome.get("inside_box", True) else "outside the walls")
    if outside:  # the box is a hard limit: nothing outside it is a plausible placement
        return Judgement(distances, False, "outside_box", f"rests {outside}")
    return Judgement(distances, bool(verdict.plausible), verdict.clause, verdict.reason, verdict.failure)
