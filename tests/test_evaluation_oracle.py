"""The oracle is the evaluation's upper bound: under the tightened rule it packs whole orders."""

from __future__ import annotations

from pack_cell.config import load_cell_config
from pack_cell.evaluation.placers import OraclePlacer
from pack_sim.packing_sim import PackingSim


def test_the_oracle_packs_the_thesis_order_and_a_ten_item_order_stably_and_plausibly() -> None:
    sim = PackingSim(n_points=3000)
    oracle = OraclePlacer()
    orders = [
        list(load_cell_config().thesis_order),
        [
            "strawberry",
            "apple",
            "peach",
            "pear",
            "pear",
            "cracker_box",
            "orange",
            "lemon",
            "strawberry",
            "lemon",
        ],
    ]
    for j, order in enumerate(orders):
        sim.reset(seed=j, items=[])
        placements = [oracle.place(sim, item, i) for i, item in enumerate(order)]
        assert all(p.success for p in placements), [(p.item, p.clause) for p in placements]
        assert placements[0].clause == "corner"
        assert all(p.trials <= oracle.max_trials for p in placements)
        assert len(sim.item_states()) == len(order)
