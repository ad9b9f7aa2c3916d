"""The packer's order report: rates over defined values, n.a. where a class is absent, files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pack_cell.order_report import order_summary, save_packed_box_png, write_order_report
from pack_msgs_py.payloads import PackedItem, SceneItemState


def _item(index: int, name: str, hard: bool, **kw) -> PackedItem:
    fields = dict(
        order_id="o",
        index=index,
        item=name,
        hard=hard,
        placed=True,
        x=0.01 * index,
        y=0.0,
        z=0.0,
        yaw=0.0,
        score=0.9,
        attempts=1,
        stable=True,
        ms=None,
        md=None,
        ms_lt_md=None,
        plausible=True,
        clause="empty_box",
        final_position=(0.01 * index, 0.0, 0.0),
        present_s=0.1,
        predict_s=0.4,
        place_s=0.2,
        sense_s=0.1,
        total_s=1.0,
    )
    fields.update(kw)
    return PackedItem(**fields)


ITEMS = [
    _item(0, "sugar_box", True),
    _item(1, "apple", False, md=0.1, plausible=False, clause="near_other"),
    _item(2, "chips_can", True, ms=0.05, md=0.12, ms_lt_md=True, stable=False, total_s=2.0),
    _item(3, "orange", False, placed=False, stable=False, plausible=False, error="no prediction within 20 s"),
]


def test_summary_counts_only_placed_items_and_defined_ms_md() -> None:
    s = order_summary(ITEMS)
    assert (s["items"], s["placed"]) == (4, 3)
    assert s["stable_rate"] == 2 / 3 and s["plausible_rate"] == 2 / 3
    assert s["stable_and_plausible_rate"] == 1 / 3
    assert s["ms_lt_md_rate"] == 1.0 and s["ms_lt_md_defined"] == 1
    assert s["mean_ms"] == 0.05 and np.isclose(s["mean_md"], 0.11)
    assert np.isclose(s["mean_total_s"], 4 / 3)
    assert order_summary([])["stable_rate"] is None


def test_report_files_hold_every_item_and_mark_absent_classes(tmp_path: Path) -> None:
    md_path = write_order_report(
        tmp_path / "r",
        "o",
        ["sugar_box", "apple", "chips_can", "orange"],
        ITEMS,
        {"checkpoint": "developed", "seconds": 5.0, "figures": ["x/step_01.png"]},
    )
    text = md_path.read_text()
    assert (
        "| 1 | sugar_box | hard | +0.000 | +0.000 | 0 | 0.90 | 1 | off | yes | n.a. | n.a. | n.a. |" in text
    )
    assert "| 3 | chips_can | hard |" in text and "| 0.050 | 0.120 | yes |" in text
    assert "no prediction within 20 s" in text and "![step_01](step_01.png)" in text
    data = json.loads((tmp_path / "r" / "results.json").read_text())
    assert [i["item"] for i in data["items"]] == ["sugar_box", "apple", "chips_can", "orange"]
    assert data["items"][0]["ms"] is None and data["summary"]["placed"] == 3
    assert not list((tmp_path / "r").glob("*.tmp*"))  # written atomically, nothing left over


def test_packed_box_figure_is_written(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.uniform(-0.2, 0.2, (500, 2)), rng.uniform(0, 0.1, 500)]).astype(np.float32)
    state = [
        SceneItemState(
            name="apple",
            instance="apple#0",
            hard=False,
            stackable=False,
            position=(0.0, 0.0, 0.0),
            quaternion_wxyz=(1, 0, 0, 0),
            size=(0.07, 0.07, 0.07),
        )
    ]
    path = save_packed_box_png(tmp_path / "box.png", xyz, None, state, ITEMS)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_legend_says_what_n_a_means_and_what_the_rule_decided_on(tmp_path: Path) -> None:
    """A soft item on the floor with only hard boxes in the box reads MS n.a., MD to the box, and
    the rule's far_from_other (issue 37: it read "MS 0.131, MD n.a." beside that verdict, the
    special case counting the box as its class); the legend says what n.a. means for each clause
    and where the special case holds."""
    row = _item(1, "apple", False, md=0.131, plausible=False, clause="far_from_other")
    text = write_order_report(tmp_path / "r", "o", ["sugar_box", "apple"], [ITEMS[0], row], {}).read_text()
    assert "| n.a. | 0.131 | n.a. | no | far_from_other |" in text
    assert "MS n.a.: the first of its class" in text and "clause far_from_other" in text
    assert "both n.a.: an empty box" in text and "only where it came to rest on one" in text
