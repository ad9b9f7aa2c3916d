"""Items whose size cannot work are refused by name: one larger than the box (it was 'box full' in
an empty box) and one smaller than a millimetre (it was 'float division by zero')."""

from __future__ import annotations

from pathlib import Path

import pytest
import trimesh

from pack_msgs_py.box import DEFAULT_BOX
from pack_sim.assets.item_library import MIN_EXTENT, ItemLibrary
from pack_sim.geometry import RIM_TOLERANCE, does_not_fit


def test_an_item_fits_the_empty_box_in_some_yaw_or_says_why() -> None:
    box = DEFAULT_BOX  # 0.4 x 0.4 x 0.3 m inside
    assert does_not_fit(box, (0.39, 0.2, 0.1)) is None
    assert "larger than the box's floor" in does_not_fit(box, (80.0, 0.1, 0.1))
    tall = box.inner_z + RIM_TOLERANCE + 0.01
    assert f"{tall:.3g} m tall" in does_not_fit(box, (0.1, 0.1, tall))


def test_an_item_thinner_than_a_millimetre_is_refused_naming_the_scale(tmp_path: Path) -> None:
    trimesh.creation.box((0.08, 0.06, 0.04)).export(tmp_path / "tiny.obj")
    (tmp_path / "catalogue.yaml").write_text(
        "items:\n  tiny: {mesh: tiny.obj, hard: true, stackable: true, mass: 0.1, scale: 0.001}\n"
    )
    library = ItemLibrary.from_files(tmp_path / "catalogue.yaml")
    with (
        pytest.warns(UserWarning),
        pytest.raises(ValueError, match=r"'tiny' measures 8e-05 x .* smaller than 1 mm"),
    ):
        library.spec("tiny")
    assert MIN_EXTENT == 0.001
