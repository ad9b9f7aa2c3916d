"""The packer's markers for RViz and Foxglove (issue 36): the pure builder (pack_cell.markers), the
RViz config's topics against what the launch plan's nodes publish, and over DDS from another
process: one item marker per item in the box after each placement, none after a reset."""

from __future__ import annotations

import ast
import importlib.util
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
import yaml

from pack_cell.box_record import BoxRecord
from pack_cell.config import load_cell_config
from pack_cell.launch_plan import cell_nodes
from pack_cell.markers import (
    ACCEPTED,
    CLASS_COLOURS,
    EXECUTED,
    REFUSED,
    CandidateMark,
    ItemMark,
    box_view,
    candidate_marks,
    cell_markers,
    record_items,
    score_colour,
)
from pack_cell.placement_loop import Verification
from pack_msgs_py import names
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.payloads import PlacementCandidate
from pack_sim.assets.item_library import ItemLibrary

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures
ROOT = Path(__file__).resolve().parents[1]
RVIZ = ROOT / "packages" / "pack_cell" / "pack_cell" / "config" / "cell.rviz"
BOX = BoxSpec()


def _rgba(m) -> tuple[float, float, float, float]:
    return (m.color.r, m.color.g, m.color.b, m.color.a)


def _in(array, ns: str) -> list:
    return [m for m in array.markers if m.ns == ns and m.action == m.ADD]


def _item(index: int, name: str, hard: bool, stackable: bool, shape: str = "box", **kw) -> ItemMark:
    return ItemMark(
        index,
        name,
        hard,
        stackable,
        shape,
        kw.pop("size", (0.1, 0.06, 0.04)),
        kw.pop("pose", (0.05 * index, 0.0, 0.0, 0.0)),
        **kw,
    )


# --- the builder ------------------------------------------------------------------------------------


def test_an_array_clears_first_then_draws_the_box_and_one_marker_per_item() -> None:
    items = [
        _item(0, "sugar_box", True, True),
        _item(1, "chips_can", True, False, "cylinder"),
        _item(2, "apple", False, False, "sphere", mesh="file:///cache/apple/visual.obj"),
        _item(3, "bag_of_rice", False, True, "bag"),
    ]
    array = cell_markers(BOX, items)
    first = array.markers[0]
    assert first.action == first.DELETEALL and first.ns == "" and first.header.frame_id == "box"
    assert all(m.action == m.ADD for m in array.markers[1:])
    assert all(m.header.frame_id == names.BOX_FRAME for m in array.markers)
    box = _in(array, "box")
    assert [m.id for m in box] == [0, 1, 2, 3, 4] and all(m.type == m.CUBE for m in box)
    floor = box[0]
    assert math.isclose(floor.scale.x, BOX.inner_x + 2 * BOX.wall) and math.isclose(floor.scale.z, BOX.floor)
    assert math.isclose(box[1].pose.position.x, BOX.half_x + BOX.wall / 2)  # the +x wall
    assert math.isclose(box[1].scale.z, BOX.inner_z + BOX.floor)
    drawn = _in(array, "items")
    assert [m.id for m in drawn] == [0, 1, 2, 3]  # one per item, id = its place in the record
    assert [m.type for m in drawn] == [
        drawn[0].CUBE,
        drawn[0].CYLINDER,
        drawn[0].MESH_RESOURCE,
        drawn[0].CUBE,
    ]
    assert (
        drawn[2].mesh_resource == "file:///cache/apple/visual.obj"
        and not drawn[2].mesh_use_embedded_materials
    )
    assert (drawn[2].scale.x, drawn[2].pose.position.z) == (1.0, 0.0)  # a mesh: its own frame, bottom centre
    assert math.isclose(drawn[0].pose.position.z, 0.02)  # a shape: its centre, half its height up
    assert (drawn[1].scale.x, drawn[1].scale.y, drawn[1].scale.z) == pytest.approx((0.1, 0.06, 0.04))
    labels = _in(array, "labels")
    assert [(m.id, m.text, m.type) for m in labels] == [
        (k, i.name, labels[0].TEXT_VIEW_FACING) for k, i in enumerate(items)
    ]
    assert not _in(array, "candidates") and not _in(array, "executed")


def test_items_are_coloured_by_class_from_one_palette() -> None:
    classes = [(True, True), (True, False), (False, True), (False, False)]
    items = [_item(k, f"item{k}", hard, stack) for k, (hard, stack) in enumerate(classes)]
    drawn = _in(cell_markers(BOX, items), "items")
    assert [_rgba(m) for m in drawn] == [pytest.approx(CLASS_COLOURS[c]) for c in classes]
    assert len({CLASS_COLOURS[c] for c in classes}) == 4
    again = _in(cell_markers(BOX, [_item(0, "other", True, True, "sphere")]), "items")
    assert _rgba(again[0]) == pytest.approx(CLASS_COLOURS[(True, True)])  # by class, not by name


def test_ids_are_stable_so_each_array_replaces_the_last() -> None:
    """The same box twice gives the same (ns, id) keys; a new item adds one; an array after a
    reset holds no item, and its DELETEALL removes the earlier ones from any viewer."""
    one = [_item(0, "sugar_box", True, True)]
    two = [*one, _item(1, "apple", False, False, "sphere")]

    def keys(array) -> list[tuple[str, int]]:
        return [(m.ns, m.id) for m in array.markers if m.action == m.ADD]

    assert keys(cell_markers(BOX, one)) == keys(cell_markers(BOX, one))
    added = set(keys(cell_markers(BOX, two))) - set(keys(cell_markers(BOX, one)))
    assert added == {("items", 1), ("labels", 1)}
    after_reset = cell_markers(BOX, [])
    assert after_reset.markers[0].action == after_reset.markers[0].DELETEALL
    assert (
        not _in(after_reset, "items") and not _in(after_reset, "labels") and len(_in(after_reset, "box")) == 5
    )
    # the viewer's state after each array: DELETEALL empties it, then the array's markers
    state: dict[tuple[str, int], object] = {}
    for array in (cell_markers(BOX, two), after_reset):
        for m in array.markers:
            if m.action == m.DELETEALL:
                state.clear()
            elif m.action == m.DELETE:
                state.pop((m.ns, m.id), None)
            else:
                state[(m.ns, m.id)] = m
    assert sorted(state) == [("box", k) for k in range(5)]


def test_a_reset_item_without_a_pose_is_a_line_of_text_beside_the_box() -> None:
    items = [
        ItemMark(0, "peach", False, False, "sphere", (0.06, 0.06, 0.06), None),
        _item(1, "apple", False, False),
    ]
    array = cell_markers(BOX, items)
    drawn = _in(array, "items")
    assert [m.id for m in drawn] == [0, 1]
    assert drawn[0].type == drawn[0].TEXT_VIEW_FACING and drawn[0].text == "peach (in the box, not located)"
    assert drawn[0].pose.position.x > BOX.half_x + BOX.wall  # outside the box
    assert [m.id for m in _in(array, "labels")] == [1]


def test_candidates_are_arrows_coloured_by_score_and_by_the_twins_verdict() -> None:
    marks = [
        CandidateMark(0.1, 0.0, 0.0, 0.0, 0.9, verdict=False, clause="near_same"),
        CandidateMark(-0.1, 0.0, 0.05, math.pi / 2, 0.5, verdict=True, executed=True),
        CandidateMark(0.0, 0.1, 0.0, 0.0, 0.1),
        CandidateMark(0.0, -0.1, 0.0, 0.0, None, verdict=False),  # a place of the twin's own
    ]
    array = cell_markers(BOX, [], marks)
    arrows = _in(array, "candidates")
    assert [m.id for m in arrows] == [0, 1, 2, 3] and all(m.type == m.ARROW for m in arrows)
    assert [_rgba(m) for m in arrows] == [pytest.approx(score_colour(c.score)) for c in marks]
    low, mid, high = score_colour(0.0), score_colour(0.5), score_colour(1.0)
    assert sum(high[:3]) > sum(mid[:3]) > sum(low[:3])  # brighter with the score
    assert score_colour(2.0) == high and score_colour(-1.0) == low and score_colour(float("nan")) != high
    # the arrow points along the yaw and is centred over the place
    q = arrows[1].pose.orientation
    assert math.isclose(2 * math.atan2(q.z, q.w), math.pi / 2)
    assert math.isclose(arrows[1].pose.position.y + arrows[1].scale.x / 2, 0.0, abs_tol=1e-9)
    assert arrows[1].pose.position.z > 0.05
    verdicts = _in(array, "verdicts")
    assert [(m.id, _rgba(m)) for m in verdicts] == [
        (0, pytest.approx(REFUSED)),
        (1, pytest.approx(ACCEPTED)),
        (3, pytest.approx(REFUSED)),
    ]
    executed = _in(array, "executed")
    assert [(m.id, m.type) for m in executed] == [(0, executed[0].ARROW), (1, executed[0].TEXT_VIEW_FACING)]
    assert _rgba(executed[0]) == pytest.approx(EXECUTED) and executed[0].scale.x > arrows[1].scale.x
    assert executed[1].text == "(-0.100, +0.000) yaw 90 deg, score 0.50, twin: accepted"


def test_candidate_marks_join_the_network_and_the_twin() -> None:
    network = (
        PlacementCandidate(x=0.1, y=0.0, z=0.02, yaw=0.0, score=0.8),
        PlacementCandidate(x=-0.1, y=0.05, z=0.0, yaw=0.0, score=0.6),
    )
    rule_place = PlacementCandidate(x=-0.17, y=-0.17, z=0.0, yaw=math.pi / 2, score=0.3)
    verification = Verification(
        chosen=rule_place,
        checked=2,
        chosen_rank=2,
        accepted=True,
        clause="corner",
        reason="",
        verdicts=((0.1, 0.0, 0.0, False, "near_same"), (-0.17, -0.17, math.pi / 2, True, "corner")),
        build_s=0.1,
        seconds=0.2,
        rule_checked=1,
        source="rule",
    )
    marks = candidate_marks(network, verification, executed=(-0.17, -0.17, math.pi / 2))
    assert [(m.x, m.score, m.verdict, m.executed) for m in marks] == [
        (0.1, 0.8, False, False),
        (-0.1, 0.6, None, False),
        (-0.17, 0.3, True, True),  # the twin's own place: its score from the verification
    ]
    assert marks[0].clause == "near_same" and marks[2].z == 0.0  # no twin: on the floor
    # the executed command clipped into the walls is none of them: added, flagged
    clipped = candidate_marks(network, None, executed=(0.2, 0.0, 0.0))
    assert [(m.x, m.executed, m.verdict) for m in clipped] == [
        (0.1, False, None),
        (-0.1, False, None),
        (0.2, True, None),
    ]


def test_record_items_come_from_the_record_never_from_a_simulator(tmp_path: Path) -> None:
    """Releases at their release pose, resting on what was released under them before; reset
    items without a twin have no pose; an item is a mesh only where its asset is on disk."""
    library = ItemLibrary(asset_dir=tmp_path)  # an empty asset cache
    record = BoxRecord()
    record.reset(("peach",))
    record.release("sugar_box", 0.1, -0.05, math.pi / 2)
    record.release("apple", 0.1, -0.04, 0.0)  # dropped onto the sugar box
    record.release("lemon", -0.1, 0.1, 0.0)  # beside it, on the floor
    record.release("plum", 0.5, 0.0, 0.0)  # commanded past a wall: drawn clipped into the box
    items = record_items(record, library, BOX)
    assert [(i.index, i.name, i.how) for i in items] == [
        (0, "peach", ""),
        (1, "sugar_box", "release"),
        (2, "apple", "release"),
        (3, "lemon", "release"),
        (4, "plum", "release"),
    ]
    assert items[0].pose is None
    assert items[1].pose == pytest.approx((0.1, -0.05, 0.0, math.pi / 2))
    assert items[2].pose == pytest.approx((0.1, -0.04, library.spec("sugar_box").size[2], 0.0))
    assert items[3].pose == pytest.approx((-0.1, 0.1, 0.0, 0.0))
    assert items[4].pose[:2] == pytest.approx((BOX.half_x, 0.0))
    assert (items[1].hard, items[1].stackable, items[2].hard) == (True, True, False)
    assert all(i.mesh == "" for i in items)  # no asset on disk: shapes
    # the asset on disk (the simulator or a twin wrote it), the item is drawn with its mesh
    library.asset("sugar_box")
    mesh = record_items(record, library, BOX)[1].mesh
    assert mesh == (tmp_path / library.asset_folder("sugar_box").name / "visual.obj").resolve().as_uri()
    assert Path(mesh.removeprefix("file://")).is_file()
    assert record_items(record, ItemLibrary(asset_dir=tmp_path), BOX)[1].mesh == mesh  # another process
    array = box_view(BOX, record, library)
    assert [m.id for m in _in(array, "items")] == [0, 1, 2, 3, 4]
    assert _in(array, "items")[1].type == array.markers[0].MESH_RESOURCE
    assert [m.id for m in _in(array, "labels")] == [1, 2, 3, 4]  # the unlocated peach: its text only


def test_record_items_take_the_twins_located_poses() -> None:
    """Where a twin of this record located an item, that pose; an instance the twin holds under
    another name (a twin of another box) is not used."""
    from pack_cell.twin import Located, release_instance, reset_instance
    from pack_perception.item_registration import ItemPose

    class Twin:  # what record_items reads of a BoxTwin
        located = [
            Located(reset_instance("peach", 0), "peach", ItemPose(-0.1, 0.1, 0.0, 0.3), 0.98, "reset"),
            Located(release_instance("lemon", 0), "lemon", ItemPose(0.0, 0.0, 0.0, 0.0), 0.98, "release"),
        ]

    record = BoxRecord()
    record.reset(("peach",))
    record.release("sugar_box", 0.1, -0.05, 0.0)
    items = record_items(record, ItemLibrary(), BOX, Twin())  # type: ignore[arg-type]
    assert items[0].pose == pytest.approx((-0.1, 0.1, 0.0, 0.3)) and items[0].how == "reset"
    assert items[1].pose == pytest.approx((0.1, -0.05, 0.0, 0.0)) and items[1].how == "release"


# --- the RViz config --------------------------------------------------------------------------------

DISPLAY_TYPES = {  # RViz display class -> the message type it shows
    "rviz_default_plugins/PointCloud2": "PointCloud2",
    "rviz_default_plugins/MarkerArray": "MarkerArray",
    "rviz_default_plugins/Pose": "PoseStamped",
    "rviz_default_plugins/PoseArray": "PoseArray",
}


def _displays(displays: list) -> list[dict]:
    out = []
    for d in displays:
        out.append(d)
        out += _displays(d.get("Displays", []))  # a group
    return out


def _published(module: str) -> dict[str, str]:
    """The topics a node module publishes: every create_publisher / create_lifecycle_publisher /
    _publisher(Type, NAME, ...) call whose NAME is a pack_msgs_py.names constant -> its type."""
    source = Path(importlib.util.find_spec(module).origin).read_text()  # type: ignore[union-attr, arg-type]
    out = {}
    for node in ast.walk(ast.parse(source)):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in ("create_publisher", "create_lifecycle_publisher", "_publisher")
            and len(node.args) >= 2
            and isinstance(node.args[1], ast.Name)
            and hasattr(names, node.args[1].id)
        ):
            kind = node.args[0]
            out[getattr(names, node.args[1].id)] = kind.attr if isinstance(kind, ast.Attribute) else kind.id  # type: ignore[attr-defined]
    return out


def _plan_publishes(source: str) -> dict[str, str]:
    """Absolute topic -> type of what the plan's nodes publish (their remappings applied), for a
    scene source, in the root namespace."""
    out = {}
    for node in cell_nodes(load_cell_config(), {"scene_source": source}):
        remap = dict(node.remappings)
        for topic, kind in _published(node.module).items():
            out["/" + remap.get(topic, topic)] = kind
    return out


def test_the_rviz_config_shows_only_topics_the_launch_plans_nodes_publish() -> None:
    config = yaml.safe_load(RVIZ.read_text())
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == names.BOX_FRAME
    shown = {
        d["Topic"]["Value"]: d for d in _displays(manager["Displays"]) if isinstance(d.get("Topic"), dict)
    }
    assert set(shown) == {
        "/" + names.SCENE_CLOUD_TOPIC,
        "/" + names.HEATMAP_TOPIC,
        "/" + names.MARKERS_TOPIC,
        "/" + names.BEST_PLACEMENT_TOPIC,
        "/" + names.TOP_K_TOPIC,
    }
    for source in ("sim", "topic", "bag"):
        published = _plan_publishes(source)
        assert published["/" + names.MARKERS_TOPIC] == "MarkerArray"  # packer_node's
        for topic, display in shown.items():
            assert topic in published, (
                f"{topic} ({display['Name']}): no node of the {source} plan publishes it"
            )
            assert DISPLAY_TYPES[display["Class"]] == published[topic], (topic, display["Class"])
            # every one of them is latched: the display asks for the last sample
            assert display["Topic"]["Durability Policy"] == "Transient Local", topic
            assert display["Topic"]["Reliability Policy"] == "Reliable", topic
    heatmap = shown["/" + names.HEATMAP_TOPIC]
    assert heatmap["Color Transformer"] == "Intensity" and heatmap["Channel Name"] == "affordance"
    assert shown["/" + names.SCENE_CLOUD_TOPIC]["Color Transformer"] == "RGB8"


def test_the_rviz_config_is_installed_with_the_package(monkeypatch: pytest.MonkeyPatch) -> None:
    """setup.py puts it in share/pack_cell/config (ros2 pkg prefix) and in the Python package."""
    import runpy

    import setuptools

    package = ROOT / "packages" / "pack_cell"
    seen: dict = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kw: seen.update(kw))
    monkeypatch.chdir(package)
    runpy.run_path(str(package / "setup.py"))
    data = dict(seen["data_files"])
    assert "pack_cell/config/cell.rviz" in data["share/pack_cell/config"]
    assert "config/*.rviz" in seen["package_data"]["pack_cell"]


# --- over DDS ---------------------------------------------------------------------------------------


def _item_markers(array) -> list[tuple[int, str]]:
    """(id, label) of the item markers an array adds (after its DELETEALL)."""
    labels = {m.id: m.text for m in _in(array, "labels")}
    return [(m.id, labels.get(m.id, m.text)) for m in _in(array, "items")]


@pytest.mark.dds
def test_a_probe_in_another_process_sees_the_box_as_the_packer_knows_it(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """After each placement one item marker per item in the box; after the reset before the
    next order, the previous order's items are gone; a probe that subscribes late gets the last
    array; every topic of the RViz config has a publisher among the running cell's nodes."""
    from visualization_msgs.msg import MarkerArray

    from pack_msgs_py import latched_qos

    arrays = listener.collect(MarkerArray, names.MARKERS_TOPIC, latched_qos())
    cell.start("pack_sim.sim_node")
    cell.start("pack_affordance.affordance_node")
    packer = cell.start("pack_cell.packer_node", report_dir=str(tmp_path / "reports"), verify=False)
    assert listener.spin_until(lambda: "ready" in cell.log(packer), 120.0), cell.log(packer)
    assert listener.spin_until(lambda: bool(arrays), 20.0), "no markers from the packer at start-up"
    assert _item_markers(arrays[-1]) == [] and len(_in(arrays[-1], "box")) == 5

    order = ["sugar_box", "apple", "chips_can"]
    call = listener.order(order, "first")
    seen: list[list[tuple[int, str]]] = []  # the items of each array, as received

    def track() -> None:
        while len(seen) < len(arrays):
            seen.append(_item_markers(arrays[len(seen)]))

    result, _ = call.result()
    track()
    assert result.completed, result
    # each placement: an array with exactly the items placed so far, in the order they were
    expected = [[(k, name) for k, name in enumerate(order[: n + 1])] for n in range(len(order))]
    found = [s for s in seen if s in expected]
    assert [s for k, s in enumerate(found) if k == 0 or s != found[k - 1]] == expected, seen
    assert all(a.markers[0].action == a.markers[0].DELETEALL for a in arrays)
    assert _in(arrays[-1], "executed"), "the executed placement is highlighted"
    assert all(m.header.frame_id == names.BOX_FRAME for a in arrays for m in a.markers)

    # a probe that subscribes now gets the last array (latched), with the three items
    late = listener.collect(MarkerArray, names.MARKERS_TOPIC, latched_qos())
    assert listener.spin_until(lambda: bool(late), 10.0), "no latched array for a late probe"
    assert _item_markers(late[-1]) == expected[-1]

    # the second order (checked in the twin): the packer resets the box first; the array after
    # the reset holds no items; then the new order's items
    before = len(arrays)
    second = listener.order(["orange", "lemon"], "second", verify=True)
    result, _ = second.result()
    track()
    assert result.completed, result
    after = seen[before:]
    assert [] in after, after
    assert after[after.index([]) :][-1] == [(0, "orange"), (1, "lemon")], after
    reset = arrays[before + after.index([])]
    assert not _in(reset, "candidates") and reset.markers[0].action == reset.markers[0].DELETEALL
    checked = [a for a in arrays[before:] if _in(a, "verdicts")]
    assert checked, "the twin's verdicts on the candidates it checked"

    # every topic the RViz config shows has a publisher among the running nodes
    config = yaml.safe_load(RVIZ.read_text())
    topics = [
        d["Topic"]["Value"]
        for d in _displays(config["Visualization Manager"]["Displays"])
        if isinstance(d.get("Topic"), dict)
    ]
    deadline = time.monotonic() + 10
    while True:
        missing = [t for t in topics if not listener.main.get_publishers_info_by_topic(t)]
        if not missing or time.monotonic() > deadline:
            break
        listener.spin_until(lambda: False, 0.5)
    assert not missing, missing
    assert "Traceback" not in cell.log(packer) and "markers not published" not in cell.log(packer)
