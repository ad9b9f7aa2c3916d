"""The catalogue matches thesis table 2.1 and YCB's published sizes and masses."""

from __future__ import annotations

import pytest

from pack_sim.assets.catalogue import CATALOGUE, NOVEL_ITEMS, TRAINING_ITEMS, UnknownItemError, get_item

TABLE_2_1 = {  # name: (hard, stackable)
    "cracker_box": (True, True),
    "sugar_box": (True, True),
    "chips_can": (True, False),
    "bleach_cleanser": (True, False),
    "pudding_box": (False, True),
    "gelatin_box": (False, True),
    "banana": (False, False),
    "apple": (False, False),
    "orange": (False, False),
    "lemon": (False, False),
    "strawberry": (False, False),
    "peach": (False, False),
    "pear": (False, False),
    "plum": (False, False),
}
YCB_MASS_G = {
    "cracker_box": 411,
    "sugar_box": 514,
    "chips_can": 205,
    "bleach_cleanser": 1131,
    "pudding_box": 187,
    "gelatin_box": 97,
    "banana": 66,
    "apple": 68,
    "orange": 47,
    "lemon": 29,
    "strawberry": 18,
    "peach": 33,
    "pear": 49,
    "plum": 25,
}
YCB_DIMS_MM = {
    "cracker_box": (60, 158, 210),
    "sugar_box": (38, 89, 175),
    "chips_can": (75, 75, 250),
    "bleach_cleanser": (65, 98, 250),
    "pudding_box": (35, 89, 110),
    "gelatin_box": (28, 73, 85),
    "apple": (72, 75, 75),
    "orange": (71, 73, 73),
    "peach": (57, 59, 59),
    "plum": (50, 52, 52),
    "lemon": (54, 54, 68),
    "strawberry": (44, 44, 55),
    "pear": (66, 66, 100),
}


def test_training_items_are_table_2_1_with_its_labels():
    assert set(TRAINING_ITEMS) == set(TABLE_2_1)
    for name, (hard, stackable) in TABLE_2_1.items():
        spec = get_item(name)
        assert (spec.hard, spec.stackable) == (hard, stackable), name


def test_masses_and_sizes_follow_ycb():
    for name, grams in YCB_MASS_G.items():
        assert get_item(name).mass == pytest.approx(grams / 1000)
    for name, dims in YCB_DIMS_MM.items():
        # Same extents, in whatever resting orientation the catalogue chose.
        assert sorted(round(v * 1000) for v in get_item(name).size) == sorted(dims), name
    banana = get_item("banana")
    assert banana.size[0] == pytest.approx(0.190) and banana.size[2] == pytest.approx(0.036)


def test_novel_items_are_held_out_one_soft_one_hard():
    assert len(NOVEL_ITEMS) >= 2
    assert not set(NOVEL_ITEMS) & set(TRAINING_ITEMS)
    assert {get_item(n).hard for n in NOVEL_ITEMS} == {True, False}
    assert all(CATALOGUE[n].novel for n in NOVEL_ITEMS)


def test_unknown_item_error_names_the_item_and_the_choices():
    with pytest.raises(UnknownItemError) as err:
        get_item("durian")
    assert "durian" in str(err.value) and "apple" in str(err.value)
