"""Packing an order with the shipped model (real SAPIEN), and the MS/MD distances on hand-made scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pack_affordance.checkpoint import shipped_checkpoint
from pack_affordance.inference import AffordancePredictor
from pack_affordance.packing import Packer, semantic_distances
from pack_sim.catalogue import UnknownItemError
from pack_sim.plausibility import SceneItem


def item(hard: bool, x: float, y: float) -> SceneItem:
    return SceneItem("thing", f"thing_{x}_{y}", hard, True, (x, y, 0.0), (0.05, 0.05, 0.05))


def test_ms_md_are_nearest_same_and_other_class_centres():
    scene = [item(True, 0.1, 0.0), item(True, -0.1, 0.1), item(False, 0.0, -0.1)]
    ms, md = semantic_distances((0.1, 0.1), True, scene)
    assert ms == pytest.approx(0.1) and md == pytest.approx(math.hypot(0.1, 0.2))
    ms, md = semantic_distances((0.0, 0.0), False, scene)
    assert ms == pytest.approx(0.1) and md == pytest.approx(0.1)
    ms, md = semantic_distances((0.0, 0.0), False, scene[:2])  # no soft item in the box: MS n.a.
    assert math.isnan(ms) and md == pytest.approx(0.1)
    assert all(math.isnan(v) for v in semantic_distances((0, 0), True, []))


def test_packer_places_an_order_and_judges_every_step(sim):
    packer = Packer(sim, AffordancePredictor(shipped_checkpoint("developed")), retries=1)
    sim.reset(21, [], "semantic")
    steps = packer.pack(["sugar_box", "apple", "chips_can"], seed=21)
    assert [s.item for s in steps] == ["sugar_box", "apple", "chips_can"]
    assert len(sim.item_states()) == 3
    first, second, third = steps
    assert math.isnan(first.ms) and math.isnan(first.md) and first.clause in ("corner", "support", "on_item")
    assert math.isnan(second.ms) and second.md > 0  # apple: only a hard item in the box
    assert not math.isnan(third.ms) and not math.isnan(third.md)
    for s in steps:
        assert 1 <= s.attempts <= 2 and 0 <= s.score <= 1
        assert set(s.seconds) == {"sense", "predict", "place"}
        d = s.to_dict()
        assert d["stable"] == s.stable and "heatmap" not in d
        assert np.isfinite(d["outcome"]["final_position"]).all()
    with pytest.raises(UnknownItemError, match="durian"):
        packer.pack(["durian"])
