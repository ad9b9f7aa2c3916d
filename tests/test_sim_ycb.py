"""The real-YCB loader, on a small non-convex textured OBJ the test writes in the YCB layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pack_sim.assets.item_cloud import item_cloud
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.assets.ycb import YCBFormatError, load_ycb_mesh
from pack_sim.trial import run_trial
from pack_sim.world import PackingWorld

# An L-shaped prism (x, y in metres; the reflex vertex first so a fan triangulates it).
L_OUTLINE = [(0.02, 0.02), (0.02, 0.08), (0.0, 0.08), (0.0, 0.0), (0.08, 0.0), (0.08, 0.02)]
HEIGHT = 0.04


def write_ycb_l_shape(root: Path, folder: str = "004_sugar_box") -> Path:
    """NNN_name/google_16k/textured.obj + textured.mtl + texture_map.png; left half red, right half blue."""
    mesh_dir = root / folder / "google_16k"
    mesh_dir.mkdir(parents=True)
    tex = np.zeros((64, 64, 3), np.uint8)
    tex[:, :32] = (220, 30, 30)
    tex[:, 32:] = (30, 60, 220)
    Image.fromarray(tex).save(mesh_dir / "texture_map.png")
    (mesh_dir / "textured.mtl").write_text("newmtl mat\nKd 1 1 1\nmap_Kd texture_map.png\n")
    n = len(L_OUTLINE)
    lines = ["mtllib textured.mtl", "usemtl mat"]
    for z in (0.0, HEIGHT):
        lines += [f"v {x} {y} {z}" for x, y in L_OUTLINE]
    lines += [f"vt {x / 0.08:.4f} {y / 0.08:.4f}" for x, y in L_OUTLINE]
    faces = []
    for k in range(1, n - 1):  # bottom (facing down) and top fans
        faces.append((0, k + 1, k))
        faces.append((n, n + k, n + k + 1))
    for k in range(n):  # side walls
        a, b = k, (k + 1) % n
        faces += [(a, b, b + n), (a, b + n, a + n)]
    lines += ["f " + " ".join(f"{v + 1}/{v % n + 1}" for v in face) for face in faces]
    (mesh_dir / "textured.obj").write_text("\n".join(lines) + "\n")
    return root / folder


def test_ycb_model_loads_with_texture_colours_and_convex_parts(tmp_path):
    folder = write_ycb_l_shape(tmp_path / "ycb")
    mesh = load_ycb_mesh(folder, "sugar_box")
    np.testing.assert_allclose(mesh.extents, (0.08, 0.08, HEIGHT), atol=1e-6)
    lo, hi = mesh.visual.bounds
    np.testing.assert_allclose([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], 0, atol=1e-6)
    assert len(mesh.collision_parts) >= 2  # the L is decomposed, not one hull
    lib = ItemLibrary(ycb_root=tmp_path / "ycb", asset_dir=tmp_path / "assets")
    cloud = item_cloud("sugar_box", 4000, library=lib)
    red = cloud.rgb[:, 0] > 150
    blue = cloud.rgb[:, 2] > 150
    assert red.sum() > 500 and blue.sum() > 500 and not (red & blue).any()
    # Texture u follows x: red points lie on the left half of the model.
    assert cloud.xyz[red, 0].mean() < cloud.xyz[blue, 0].mean()


def test_ycb_item_drops_in_the_world_with_its_real_size(tmp_path):
    write_ycb_l_shape(tmp_path / "ycb")
    lib = ItemLibrary(ycb_root=tmp_path / "ycb", asset_dir=tmp_path / "assets")
    assert lib.spec("sugar_box").size == pytest.approx((0.08, 0.08, HEIGHT))
    assert lib.spec("apple").size == pytest.approx((0.075, 0.075, 0.072))  # not in the folder: generated
    out = run_trial(PackingWorld(lib), "sugar_box", 0.0, 0.0)
    assert out.stable and out.support == "floor"


def test_malformed_ycb_folders_are_refused_with_a_reason(tmp_path):
    with pytest.raises(YCBFormatError, match="does not exist"):
        load_ycb_mesh(tmp_path / "nothing", "x")
    (tmp_path / "001_chips_can" / "google_16k").mkdir(parents=True)
    with pytest.raises(YCBFormatError, match="textured.obj"):
        load_ycb_mesh(tmp_path / "001_chips_can", "chips_can")
    folder = write_ycb_l_shape(tmp_path, "002_master_chef_can")
    (folder / "google_16k" / "textured.obj").write_text("this is not an obj file\n")
    with pytest.raises(YCBFormatError):
        load_ycb_mesh(folder, "can")
