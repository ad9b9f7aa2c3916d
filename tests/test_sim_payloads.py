"""The simulator's results fit the suite's JSON contract (what the nodes will publish)."""

from __future__ import annotations

from pack_msgs_py.payloads import PlacementResult, SceneState
from pack_sim.packing_sim import PackingSim, placement_result


def test_scene_state_and_placement_result_round_trip_as_json():
    sim = PackingSim(n_points=1000)
    sim.reset(seed=4, items=["cracker_box", "plum"])
    state = sim.scene_state(stamp=12.5)
    back = SceneState.from_json(state.to_json())
    assert back == state and back.seed == 4
    assert [i.name for i in back.items] == ["cracker_box", "plum"]
    assert back.items[0].hard and back.items[0].stackable and not back.items[1].hard

    outcome = sim.trial("sugar_box", -0.1, -0.1)
    result = placement_result(outcome, request_id="r1")
    parsed = PlacementResult.from_json(result.to_json())
    assert parsed.request_id == "r1" and parsed.stable == outcome.stable
    assert parsed.final_position == outcome.final_position and parsed.support == outcome.support
