"""The box's twin: built from the camera cloud, the cell's own record and the catalogue only; it
finds the items where the cloud shows them and judges a candidate as the simulator would.

The tests build real scenes in the real simulator and render them with its camera; they read the
simulator's ground truth to check the twin, which never sees it.
"""

from __future__ import annotations

import ast
import inspect
import math
from pathlib import Path

import numpy as np
import pytest
import sapien

from pack_cell.box_record import BoxRecord
from pack_cell.judgement import judge_placement
from pack_cell.twin import UNKNOWN, BoxTwin
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.poses import wxyz_to_yaw, xyzw_to_wxyz, yaw_to_quaternion
from pack_sim.plausibility import SceneItem

ROOT = Path(__file__).resolve().parents[1]
XY_TOLERANCE = 0.01  # m: where the twin puts an item against where it is
YAW_TOLERANCE_DEG = 6.0  # boxes, modulo their half turn


def _cloud(sim) -> np.ndarray:
    return sim.observe(seed=0, instances=False).cloud.xyz


def _yaw_error_deg(a: float, b: float, period: float = math.pi) -> float:
    d = (a - b) % period
    return math.degrees(min(d, period - d))


def _truth(sim) -> dict[str, dict]:
    return {s["instance"]: s for s in sim.item_states()}


def _sim_judgement(sim, item: str, x: float, y: float, yaw: float):
    """What the simulator says of the same drop (its ground truth), as the evaluation judges it."""
    outcome = sim.trial(item, x, y, yaw)
    scene = [SceneItem.from_state(s) for s in sim.item_states()]
    result = {**outcome.to_dict(), "outside": sim.outside_reason(outcome) or ""}
    j = judge_placement(sim.library.spec(item), (x, y), result, scene, sim.world.box)
    clause = "unstable" if not outcome.stable and not result["outside"] else j.clause
    return outcome.stable and j.plausible, clause


def test_the_twin_reads_only_the_cloud_the_record_and_the_catalogue() -> None:
    """Its inputs are the three a real cell has; it imports nothing that holds a simulator's state."""
    params = list(inspect.signature(BoxTwin.build).parameters)
    assert params[:4] == ["scene_xyz", "record", "library", "box"]
    tree = ast.parse((ROOT / "packages/pack_cell/pack_cell/twin.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not imported & {"pack_sim.packing_sim", "pack_sim.sim_node", "pack_sim.scene_generation"}
    assert "pack_msgs_py.payloads" not in imported  # no SceneState, no PlacementResult


def test_the_twin_places_moved_items_where_the_cloud_shows_them(sim) -> None:
    """A release nudged 1.5 cm and turned 15 degrees, and one that rolled 9 cm away from where it
    was released: the twin finds both where the camera sees them, not where they were let go."""
    sim.reset(7, [], "semantic")
    record = BoxRecord()
    for name, x, y, yaw in (("sugar_box", -0.1, -0.08, 0.0), ("cracker_box", 0.09, 0.07, math.pi / 2)):
        sim.place(name, x, y, yaw)
        record.release(name, x, y, yaw)
    by_name = {placed.spec.name: placed for placed in sim.world.items.values()}
    sugar, cracker = by_name["sugar_box"], by_name["cracker_box"]
    p = sugar.position
    sugar.entity.set_pose(
        sapien.Pose([p[0] + 0.012, p[1] + 0.009, p[2]], xyzw_to_wxyz(yaw_to_quaternion(math.radians(15))))
    )
    p, q = cracker.position, cracker.quaternion_wxyz
    cracker.entity.set_pose(sapien.Pose([p[0] - 0.09, p[1], p[2]], q))  # rolled away
    sim.world.settle()
    twin = BoxTwin.build(_cloud(sim), record, sim.library, sim.world.box)
    truth = {s["name"]: s for s in sim.item_states()}
    assert [loc.name for loc in twin.located] == ["sugar_box", "cracker_box"]
    for loc in twin.located:
        state = truth[loc.name]
        err = math.hypot(loc.pose.x - state["position"][0], loc.pose.y - state["position"][1])
        assert err < XY_TOLERANCE, (loc, state["position"])
        assert _yaw_error_deg(loc.pose.yaw, wxyz_to_yaw(state["quaternion_wxyz"])) < YAW_TOLERANCE_DEG
    assert twin.located[1].how in ("release", "search")  # found where the cloud shows it, not let go
    assert len(twin.unknown_columns) == 0  # the record explains everything the camera sees


def test_an_item_hidden_under_one_released_onto_it_stays_where_it_is(sim) -> None:
    """A gelatin box, then a pudding box released onto it: the camera sees the pudding box's top
    only. The twin keeps the gelatin box under it (how "covered") rather than searching for it on
    another flat top, where its outline would fit as well."""
    sim.reset(7, [], "semantic")
    record = BoxRecord()
    for name, x, y, yaw in (("sugar_box", -0.1, 0.1, 0.0), ("gelatin_box", 0.06, -0.12, 0.0)):
        sim.place(name, x, y, yaw)
        record.release(name, x, y, yaw)
    sim.place("pudding_box", 0.06, -0.12, 0.0)
    record.release("pudding_box", 0.06, -0.12, 0.0)
    truth = {s["name"]: s for s in sim.item_states()}
    assert truth["pudding_box"]["position"][2] > 0.02  # it lies on the gelatin box
    twin = BoxTwin.build(_cloud(sim), record, sim.library, sim.world.box)
    for loc in twin.located:
        state = truth[loc.name]
        err = math.hypot(loc.pose.x - state["position"][0], loc.pose.y - state["position"][1])
        assert err < XY_TOLERANCE, (loc, state["position"])
        assert abs(loc.pose.z - state["position"][2]) < 0.01, (loc, state["position"])
    assert twin.located[1].how == "covered"


def test_reset_items_without_poses_are_found_and_unrecorded_ones_are_unknown(sim) -> None:
    """A reset's items (names only) are searched for; an item the record does not name becomes
    unknown geometry, and a candidate beside or on it is rejected for that."""
    sim.reset(11, ["cracker_box", "orange"], "semantic")
    truth = _truth(sim)
    twin = BoxTwin.build(_cloud(sim), BoxRecord(reset_items=("cracker_box",)), sim.library, sim.world.box)
    (loc,) = twin.located
    (box_state,) = [s for s in truth.values() if s["name"] == "cracker_box"]
    (orange,) = [s for s in truth.values() if s["name"] == "orange"]
    assert (
        math.hypot(loc.pose.x - box_state["position"][0], loc.pose.y - box_state["position"][1])
        < XY_TOLERANCE
    )
    assert len(twin.unknown_columns) > 0
    centre = twin.unknown_columns[:, :2].mean(axis=0)
    assert np.hypot(*(centre - np.asarray(orange["position"][:2]))) < 0.03  # the orange is the unknown
    # a box 1 cm beside the orange, towards the box's centre: inside the clearance of the unknown
    gap = orange["size"][0] / 2 + sim.library.spec("pudding_box").size[0] / 2 + 0.01
    x = orange["position"][0] - np.sign(orange["position"][0]) * gap
    verdict = twin.check("pudding_box", float(x), orange["position"][1], 0.0)
    assert verdict.stable and not verdict.accepted and verdict.clause == UNKNOWN, verdict


@pytest.mark.parametrize(
    "scene, acting, where, clause",
    [
        # an empty box: the first item must go into a corner
        ([], "cracker_box", (0.0, 0.0, 0.0), "corner"),
        # soft beside hard, closer to it than to its own class
        (["sugar_box", "apple"], "peach", "beside:sugar_box", "near_same"),
        # only the other class in the box: a soft item must keep far from it
        (["cracker_box"], "orange", "beside:cracker_box", "far_from_other"),
        # a hard item dropped on a soft one
        (["bread_bag"], "chips_can", "on:bread_bag", "on_item"),
    ],
)
def test_a_candidate_the_rule_refuses_is_refused_for_that_clause(sim, scene, acting, where, clause) -> None:
    sim.reset(5, scene, "semantic")
    truth = _truth(sim)
    if isinstance(where, str):
        how, name = where.split(":")
        (state,) = [s for s in truth.values() if s["name"] == name]
        x, y, z = state["position"]
        if how == "beside":  # just clear of it, towards the box's centre
            r = max(state["size"][:2]) / 2 + max(sim.library.spec(acting).size[:2]) / 2 + 0.025
            d = -np.sign([x, y]) if abs(x) + abs(y) > 0 else np.array([1.0, 0.0])
            d = d / np.linalg.norm(d)
            x, y = x + r * d[0], y + r * d[1]
        where = (float(x), float(y), 0.0)
    twin = BoxTwin.build(_cloud(sim), BoxRecord(reset_items=tuple(scene)), sim.library, sim.world.box)
    verdict = twin.check(acting, *where)
    accepted, sim_clause = _sim_judgement(sim, acting, *where)
    assert sim_clause == clause and not accepted, (sim_clause, clause)  # the case is what it says
    assert not verdict.accepted and verdict.clause == clause, verdict


def test_an_item_whose_top_stands_above_the_rim_is_outside_the_box(sim) -> None:
    """A 25 cm can standing in a 10 cm deep box: the box is a hard limit (clause outside_box)."""
    shallow = BoxSpec(inner_z=0.1)
    g = np.linspace(-0.19, 0.19, 60)
    floor = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    cloud = np.column_stack([floor, np.zeros(len(floor))])  # the camera sees an empty floor
    twin = BoxTwin.build(cloud, BoxRecord(), sim.library, shallow)
    verdict = twin.check("chips_can", -0.15, -0.15, 0.0)
    assert verdict.stable is False and verdict.clause == "outside_box" and not verdict.accepted, verdict


def test_an_unstable_drop_is_refused_as_unstable(sim) -> None:
    """A box dropped across the top of a round item does not stay put."""
    sim.reset(3, [], "semantic")
    sim.place("orange", 0.0, 0.0, 0.0)
    record = BoxRecord()
    record.release("orange", 0.0, 0.0, 0.0)
    twin = BoxTwin.build(_cloud(sim), record, sim.library, sim.world.box)
    (orange,) = _truth(sim).values()
    x, y = orange["position"][:2]
    verdict = twin.check("pudding_box", x + 0.03, y, 0.0)
    assert not verdict.stable and verdict.clause == "unstable" and not verdict.accepted, verdict
    assert _sim_judgement(sim, "pudding_box", x + 0.03, y, 0.0) == (False, "unstable")


def test_a_good_candidate_is_accepted_and_checks_leave_the_twin_as_it_was(sim) -> None:
    sim.reset(5, [], "semantic")
    twin = BoxTwin.build(_cloud(sim), BoxRecord(), sim.library, sim.world.box)
    spec = sim.library.spec("cracker_box")
    hx, hy = spec.size[0] / 2, spec.size[1] / 2
    corner = (-0.2 + hx + 0.008, -0.2 + hy + 0.008, 0.0)
    first = twin.check("cracker_box", *corner)
    assert first.accepted and first.clause == "corner", first
    again = twin.check("cracker_box", *corner)
    assert again == first.__class__(**{**first.__dict__, "seconds": again.seconds})  # same world each time
    verdicts = twin.check_all("cracker_box", [(0.0, 0.0, 0.0), corner, (0.1, 0.1, 0.0)])
    assert [v.accepted for v in verdicts] == [False, True]  # stops at the first accepted
