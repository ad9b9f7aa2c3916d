"""Every built-in can and bottle stands, as docs/packing_world.md says, whatever its mesh: the
generated one, or a YCB-style scan (standing on +z, as the YCB download has them) found under a
YCB root or named by a catalogue file's ``ycb:`` entry. Issue 37: under ``pose: auto`` a scan's
most stable resting pose laid the chips can and the bleach bottle on their side (the chips can
came out 75 mm tall, the network then placed it like a lying item)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pack_sim.assets.catalogue import CATALOGUE, ItemSpec
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.assets.mesh_items import load_catalogue_file
from pack_sim.assets.procedural_meshes import generate_item_mesh

CANS_AND_BOTTLES = [s for s in CATALOGUE.values() if s.shape in ("cylinder", "bottle")]


def _ycb_folder(spec: ItemSpec) -> str:
    return spec.ycb_id or f"9{len(spec.name):02d}_{spec.name}"  # a YCB-style folder name of its own


def _write_scan(root: Path, spec: ItemSpec) -> None:
    """The item's generated mesh as a YCB-layout scan, standing on +z at its catalogue size."""
    folder = root / _ycb_folder(spec) / "google_16k"
    folder.mkdir(parents=True)
    generate_item_mesh(spec).visual.export(folder / "textured.obj")


def test_the_catalogue_has_its_cans_and_bottles() -> None:
    names = {s.name for s in CANS_AND_BOTTLES}
    assert {"chips_can", "bleach_cleanser", "cleanser_bottle", "soup_can", "water_bottle"} <= names
    assert all(s.height > 0 for s in CANS_AND_BOTTLES)


@pytest.mark.parametrize("spec", CANS_AND_BOTTLES, ids=lambda s: s.name)
def test_every_built_in_can_and_bottle_stands_from_a_scan_too(spec: ItemSpec, tmp_path: Path) -> None:
    """Generated, at its catalogue size; from a YCB-style scan under a YCB root, the same size
    (standing: its height up), not its most stable pose (lying on its side)."""
    np.testing.assert_allclose(generate_item_mesh(spec).extents, spec.size, atol=1e-3)
    root = tmp_path / "ycb"
    _write_scan(root, spec)
    catalogue = {**CATALOGUE, spec.name: replace(spec, ycb_id=_ycb_folder(spec))}
    library = ItemLibrary(catalogue, ycb_root=root, asset_dir=tmp_path / "assets")
    size = library.spec(spec.name).size
    assert size[2] == pytest.approx(spec.height, abs=2e-3), (spec.name, size)
    np.testing.assert_allclose(sorted(size[:2]), sorted(spec.size[:2]), atol=2e-3)


def test_a_catalogue_file_ycb_entry_for_a_built_in_can_keeps_it_standing(tmp_path: Path) -> None:
    """``chips_can: {ycb: 001_chips_can}`` keeps the built-in item's labels, size and standing pose
    (it gave pose auto: lying down); a pose the entry gives is still its own."""
    spec = CATALOGUE["chips_can"]
    root = tmp_path / "ycb"
    _write_scan(root, spec)
    file = tmp_path / "items.yaml"
    file.write_text(
        "items:\n"
        "  chips_can: {ycb: 001_chips_can}\n"
        "  lying_can: {ycb: 001_chips_can, hard: true, stackable: false, mass: 0.2, pose: auto}\n"
    )
    library = ItemLibrary(load_catalogue_file(file), ycb_root=root, asset_dir=tmp_path / "assets")
    assert library.spec("chips_can").size[2] == pytest.approx(0.25, abs=2e-3)
    assert library.spec("lying_can").size[2] == pytest.approx(0.075, abs=2e-3)  # asked for: auto
