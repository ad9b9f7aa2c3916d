"""The placement loop with the twin's verifier, in-process: the real simulator, the shipped model."""

from __future__ import annotations

import pytest

from pack_affordance.inference.predictor import AffordancePredictor
from pack_affordance.network.checkpoint import shipped_checkpoint
from pack_cell.placement_loop import Prediction, pack_cell_order
from pack_cell.sim_cell import SimCell
from pack_cell.verification import TwinVerifier, VerifyConfig
from pack_msgs_py.payloads import PlacementCandidate


@pytest.fixture(scope="module")
def predictor() -> AffordancePredictor:
    return AffordancePredictor(shipped_checkpoint("developed"), threads=1)


def test_the_loop_executes_the_twins_choice_and_the_record_follows_the_box(sim, predictor) -> None:
    sim.reset(2, [], "semantic")
    verifier = TwinVerifier(sim.library, sim.world.box)
    results = pack_cell_order(
        SimCell(sim, predictor), ["cracker_box", "apple", "sugar_box"], retries=0, verifier=verifier
    )
    for item, step in results:
        assert step is not None and step.verification is not None
        v = step.verification
        assert item.checked == v.checked >= 1 and item.chosen_rank == v.chosen_rank
        assert (item.x, item.y, item.yaw) == pytest.approx((v.chosen.x, v.chosen.y, v.chosen.yaw))
        assert item.twin_accepted == v.accepted and item.twin_clause == v.clause
        assert 0 < item.twin_build_s <= item.verify_s < item.total_s
    # the record holds what the cell released, at the poses it commanded
    assert [(r.name, r.x, r.y) for r in verifier.record.releases] == [
        (i.item, pytest.approx(i.x), pytest.approx(i.y)) for i, _ in results
    ]
    # the last twin refined the first item from where the twin before it had found it, and the
    # second (released since) from where it let it come to rest
    assert [loc.how for loc in verifier.last_twin.located] == ["known", "release"]
    # and what the twin accepted, the simulator did too
    for item, _ in results:
        if item.twin_accepted:
            assert item.stable and item.plausible, item


def _middle_of_an_empty_box(sim) -> tuple[PlacementCandidate, Prediction]:
    """An empty box and one candidate in its middle: the rule wants the first item in a corner."""
    sim.reset(2, [], "semantic")
    cloud = sim.observe(seed=0, instances=False).cloud
    middle = PlacementCandidate(x=0.0, y=0.0, z=0.0, yaw=0.0, score=0.9)
    return middle, Prediction((middle,), 0.0, scene_xyz=cloud.xyz)


def test_when_no_candidate_is_accepted_the_best_is_executed_and_said_so(sim) -> None:
    """The network's candidates only (rank network, no fallback): the middle is refused and executed."""
    middle, prediction = _middle_of_an_empty_box(sim)
    config = VerifyConfig(fallback_k=0, rank="network")
    verification = TwinVerifier(sim.library, sim.world.box, config).choose("cracker_box", prediction)
    assert verification.chosen == middle and verification.chosen_rank == 1
    assert not verification.accepted and verification.clause == "corner"
    assert verification.checked == 1 and verification.rule_checked == 0 and verification.source == "network"


def test_the_twins_own_places_are_checked_when_the_networks_all_fail(sim) -> None:
    """rank network: the middle is refused (corner), then the twin's own places: a corner passes."""
    middle, prediction = _middle_of_an_empty_box(sim)
    config = VerifyConfig(rank="network")
    verification = TwinVerifier(sim.library, sim.world.box, config).choose("cracker_box", prediction)
    assert verification.accepted and verification.clause == "corner" and verification.source == "rule"
    assert verification.chosen_rank == 2 and verification.checked == 2 and verification.rule_checked == 1
    assert verification.verdicts[0][3] is False  # the network's middle, refused first
    assert sim.trial(
        "cracker_box", verification.chosen.x, verification.chosen.y, verification.chosen.yaw
    ).stable


def test_packing_checks_the_places_the_rule_prefers_first(sim) -> None:
    """rank packing: a corner (what the rule wants of a first item) is checked before the network's
    middle, which the rule refuses at its expected rest."""
    middle, prediction = _middle_of_an_empty_box(sim)
    verification = TwinVerifier(sim.library, sim.world.box).choose("cracker_box", prediction)
    assert verification.accepted and verification.clause == "corner" and verification.chosen_rank == 1
    assert verification.checked == 1 and verification.source == "rule"


def test_a_reset_starts_the_record_afresh(sim) -> None:
    verifier = TwinVerifier(sim.library, sim.world.box)
    verifier.released("apple", 0.1, 0.1, 0.0)
    verifier.record.reset(["cracker_box"])
    assert verifier.record.releases == [] and verifier.record.reset_items == ("cracker_box",)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"k": 0}, "verify_k"),
        ({"budget_s": 0.0}, "verify_budget_s"),
        ({"budget_s": float("nan")}, "verify_budget_s"),
        ({"min_distance": -1.0}, "verify_min"),
        ({"fallback_k": -1}, "verify_fallback_k"),
        ({"fallback_budget_s": 0.0}, "verify_fallback_budget_s"),
        ({"rank": "best"}, "verify_rank"),
    ],
)
def test_bad_verify_settings_are_refused_by_name(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        VerifyConfig(**kwargs)


def test_an_order_of_one_family_twice_packs(sim, predictor) -> None:
    """The twin's names for recorded items never clash with the item a check drops (an order of
    two strawberries once failed: 'item instance strawberry#0 already exists')."""
    sim.reset(4, [], "semantic")
    verifier = TwinVerifier(sim.library, sim.world.box)
    results = pack_cell_order(
        SimCell(sim, predictor), ["strawberry", "strawberry", "apple"], verifier=verifier
    )
    assert all(item.placed and item.checked >= 1 for item, _ in results), [i.error for i, _ in results]
