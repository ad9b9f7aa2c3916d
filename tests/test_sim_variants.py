"""Item variety: variants whose look is independent of their class, the families beyond table 2.1,
the held-out split, and the drop proposals of the variety data."""

from __future__ import annotations

import numpy as np
import pytest

from pack_sim.assets.catalogue import (
    CATALOGUE,
    HELD_OUT_FAMILIES,
    TRAINING_FAMILIES,
    TRAINING_ITEMS,
    UnknownItemError,
    family_of,
    get_item,
    labels_from_properties,
)
from pack_sim.assets.item_cloud import sample_item_cloud
from pack_sim.assets.procedural_meshes import generate_item_mesh
from pack_sim.assets.variants import (
    HELD_OUT_VARIANTS,
    SIZE_RANGE,
    TRAINING_VARIANTS,
    VARIANTS_PER_FAMILY,
    texture_style,
    variant_name,
)


def test_variant_names_resolve_to_deterministic_resized_items() -> None:
    a, again = get_item("apple~7"), get_item("apple~7")
    assert a == again and a.name == "apple~7" and family_of(a.name) == "apple"
    base = get_item("apple")
    assert (a.hard, a.stackable) == (base.hard, base.stackable)
    ratio = np.array(a.size) / np.array(base.size)
    assert SIZE_RANGE[0] * 0.94 <= ratio.min() and ratio.max() <= SIZE_RANGE[1] * 1.06
    assert a.size[0] == a.size[1]  # round in plan view stays round
    assert texture_style(a) is not None and texture_style(base) is None
    assert get_item("chips_can~solid_ff0000").colors == ((255, 0, 0),) * 3
    for bad in ("apple~99", "apple~solid_zz0000", "peanut~3"):
        with pytest.raises((UnknownItemError, ValueError)):
            get_item(bad)


def test_families_labels_follow_physics_and_a_family_per_label_group_is_held_out() -> None:
    assert set(TRAINING_ITEMS) <= set(TRAINING_FAMILIES)
    assert not set(TRAINING_FAMILIES) & set(HELD_OUT_FAMILIES)
    more = [CATALOGUE[n] for n in (*TRAINING_FAMILIES, *HELD_OUT_FAMILIES) if n not in TRAINING_ITEMS]
    held = {CATALOGUE[n].label for n in HELD_OUT_FAMILIES if n in {s.name for s in more}}
    assert held == {"hard stackable", "hard nonstackable", "soft stackable", "soft nonstackable"}
    assert {s.shape for s in more} >= {"box", "cylinder", "bottle", "sphere", "bag"}
    assert labels_from_properties(rigid=True, flat_top=True, bears_load=True) == "hard stackable"
    assert labels_from_properties(rigid=False, flat_top=False, bears_load=False) == "soft nonstackable"
    assert all(CATALOGUE[n].novel for n in HELD_OUT_FAMILIES)
    assert HELD_OUT_VARIANTS and set(TRAINING_VARIANTS) | set(HELD_OUT_VARIANTS) == set(
        range(VARIANTS_PER_FAMILY)
    )
    assert all(get_item(variant_name("apple", k)).novel for k in HELD_OUT_VARIANTS)
    assert not any(get_item(variant_name("apple", k)).novel for k in TRAINING_VARIANTS)


def test_colour_does_not_tell_hard_from_soft_among_training_variants() -> None:
    """The proxy the old data had: a nearest-centroid classifier on an item cloud's colour statistics
    tells hard from soft for 12 of the 14 table 2.1 items in their own look; among variants it is
    at chance."""

    def colour_features(name: str) -> np.ndarray:
        rgb = sample_item_cloud(generate_item_mesh(get_item(name)), 400, seed=0).rgb / 255.0
        return np.concatenate([rgb.mean(0), rgb.std(0)])

    def nearest_centroid_accuracy(names: list[str]) -> float:
        x = np.stack([colour_features(n) for n in names])
        y = np.array([get_item(n).hard for n in names])
        correct = 0
        for i in range(len(names)):  # leave one out
            keep = np.arange(len(names)) != i
            c_hard = x[keep & y].mean(0)
            c_soft = x[keep & ~y].mean(0)
            guess = np.linalg.norm(x[i] - c_hard) < np.linalg.norm(x[i] - c_soft)
            correct += int(guess == y[i])
        return correct / len(names)

    families = [n for n in TRAINING_FAMILIES if CATALOGUE[n].shape != "mesh"]
    variants = [variant_name(f, k) for f in families for k in TRAINING_VARIANTS[:4]]
    assert nearest_centroid_accuracy(list(TRAINING_ITEMS)) >= 0.8  # the catalogue look: a proxy
    assert nearest_centroid_accuracy(variants) < 0.65  # chance is about 0.5


def test_variant_meshes_wear_their_style_and_a_box_gets_one_panel_per_face() -> None:
    solid = generate_item_mesh(get_item("cracker_box~solid_3366cc"))
    image = np.asarray(solid.visual.visual.material.image.convert("RGB"), float)
    assert np.abs(image - [0x33, 0x66, 0xCC]).mean() < 6
    plain = generate_item_mesh(get_item("cracker_box"))
    assert np.asarray(plain.visual.visual.material.image).shape == image.shape
