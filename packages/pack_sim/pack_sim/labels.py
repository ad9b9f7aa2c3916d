"""Trial labels from raw outcomes: the one place that turns a simulated drop into a training label.

Data generation labels each trial with `judge_trial` + `label_of`; `relabel_shard` recomputes the
verdicts and labels of a stored shard from its raw outcomes (rest pose, stability, every partner
carrying or touching the item, scene items), so a changed rule or the other labeling needs no
re-simulation.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np

from pack_msgs_py.box import DEFAULT_BOX, BoxSpec
from pack_msgs_py.poses import wxyz_to_yaw
from pack_sim.plausibility import ActingItem, RuleConfig, SceneItem, Verdict, is_plausible


def judge_trial(
    acting: ActingItem,
    final_position: Sequence[float],
    final_quaternion_wxyz: Sequence[float],
    support: str,
    scene: Sequence[SceneItem],
    box: BoxSpec = DEFAULT_BOX,
    rule: RuleConfig | None = None,
    *,
    stable: bool = True,
    supports: Sequence[str] = (),
    touching: Sequence[str] = (),
) -> Verdict:
    """The plausibility verdict of where a trial's item came to rest (never plausible unstable)."""
    return is_plausible(
        acting,
        final_position,
        support,
        scene,
        box,
        wxyz_to_yaw(final_quaternion_wxyz),
        rule,
        stable=stable,
        supports=supports,
        touching=touching,
    )


def partners(text: str) -> tuple[str, ...]:
    """A shard's 'supports' / 'touching' entry ('floor|cracker_box#0') as names."""
    return tuple(p for p in str(text).split("|") if p)


def label_of(labels: str, stable: bool, plausible: bool) -> bool:
    """semantic: stable AND plausible (the developed model); stability: stable (the baseline)."""
    if labels == "semantic":
        return bool(stable and plausible)
    if labels == "stability":
        return bool(stable)
    raise ValueError(f"labels must be 'semantic' or 'stability', got {labels!r}")


def shard_scenes(arrays: dict[str, np.ndarray]) -> tuple[list[ActingItem], list[list[SceneItem]]]:
    """Each scene's acting item and the items in its box, as the rule sees them, from a shard's arrays."""
    acting = [
        ActingItem(str(n), bool(h), bool(s), tuple(float(v) for v in size))
        for n, h, s, size in zip(
            arrays["acting"], arrays["acting_hard"], arrays["acting_stackable"], arrays["acting_size"]
        )
    ]
    scenes = [[SceneItem.from_state(s) for s in json.loads(str(text))] for text in arrays["scene_items"]]
    return acting, scenes


def relabel_shard(
    arrays: dict[str, np.ndarray], labels: str, rule: RuleConfig | None = None, box: BoxSpec = DEFAULT_BOX
) -> dict[str, np.ndarray]:
    """A copy of the shard's arrays with plausible / clause / ms / md / label recomputed."""
    acting, scenes = shard_scenes(arrays)
    n = len(arrays["support"])
    supports = arrays.get("supports", arrays["support"])  # shards before the all-contacts rule
    touching = arrays.get("touching", np.full(n, ""))
    verdicts = [
        judge_trial(
            acting[k],
            pos,
            quat,
            str(sup),
            scenes[k],
            box,
            rule,
            stable=bool(stable),
            supports=partners(under),
            touching=partners(touch),
        )
        for k, pos, quat, sup, stable, under, touch in zip(
            arrays["trial_scene"],
            arrays["final_position"],
            arrays["final_quaternion_wxyz"],
            arrays["support"],
            arrays["stable"],
            supports,
            touching,
        )
    ]
    out = dict(arrays)
    out["plausible"] = np.array([v.plausible for v in verdicts], dtype=bool)
    out["clause"] = np.array([v.clause for v in verdicts] or [""], dtype=str)[: len(verdicts)]
    out["ms"] = np.array([v.ms for v in verdicts], dtype=np.float32)
    out["md"] = np.array([v.md for v in verdicts], dtype=np.float32)
    out["label"] = np.array(
        [label_of(labels, s, p) for s, p in zip(arrays["stable"], out["plausible"])], dtype=bool
    )
    return out
