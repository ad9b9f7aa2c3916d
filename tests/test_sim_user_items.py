"""Your own items from meshes: a catalogue file with a YCB-layout folder and plain mesh files (one
standing upright, one with an empty texture, one with a missing texture), in real SAPIEN, and an
order of them packed through pack_cell over DDS."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from pack_sim.assets.item_cloud import item_cloud
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.assets.mesh_items import CatalogueFileError, load_catalogue_file
from pack_sim.assets.ycb import YCBFormatError


def _textured_box(extents: tuple[float, float, float], colour: tuple[int, int, int]) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=extents)
    image = Image.new("RGB", (8, 8), colour)
    uv = np.random.default_rng(0).uniform(0, 1, (len(mesh.vertices), 2))
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=image)
    return mesh


@pytest.fixture(scope="module")
def user_items(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A YCB-layout folder made of generated meshes (a box that stands on its end, a jar whose
    texture file is empty, a melon whose texture is missing), and a catalogue file that names them:
    two from the YCB folder, the melon as a plain mesh file."""
    root = tmp_path_factory.mktemp("user_items")
    ycb = root / "ycb"
    box_dir = ycb / "099_tea_box" / "google_16k"
    box_dir.mkdir(parents=True)
    _textured_box((0.06, 0.04, 0.16), (30, 120, 40)).export(box_dir / "textured.obj")  # upright: 16 cm
    jar_dir = ycb / "098_honey_jar" / "google_16k"
    jar_dir.mkdir(parents=True)
    jar = trimesh.creation.cylinder(radius=0.035, height=0.1, sections=24)
    jar.visual = trimesh.visual.TextureVisuals(uv=np.full((len(jar.vertices), 2), 0.5))
    jar.export(jar_dir / "textured.obj")
    for mtl in jar_dir.glob("*.mtl"):  # empty the texture file the export wrote and references
        for line in mtl.read_text().splitlines():
            if line.startswith("map_Kd"):
                (jar_dir / line.split()[1]).write_bytes(b"")
    melon_dir = ycb / "097_melon" / "google_16k"
    melon_dir.mkdir(parents=True)
    trimesh.creation.icosphere(subdivisions=2, radius=0.06).export(melon_dir / "textured.obj")
    (melon_dir / "melon.mtl").write_text("newmtl melon\nKd 0.3 0.7 0.2\nmap_Kd texture_map.png\n")
    obj = (melon_dir / "textured.obj").read_text()
    (melon_dir / "textured.obj").write_text("mtllib melon.mtl\nusemtl melon\n" + obj)  # no texture_map.png
    (root / "catalogue.yaml").write_text(
        """items:
  herbal_tea: {ycb: 099_tea_box, hard: false, stackable: true, mass: 0.1}
  honey_jar: {ycb: 098_honey_jar, hard: true, stackable: false, mass: 0.45}
  melon: {mesh: ycb/097_melon/google_16k/textured.obj, hard: false, stackable: false, mass: 0.9}
"""
    )
    return root


def test_items_lie_on_their_stable_pose_and_get_a_colour_when_the_texture_fails(user_items: Path) -> None:
    with pytest.warns(UserWarning) as caught:
        library = ItemLibrary.from_files(user_items / "catalogue.yaml", user_items / "ycb")
        tea, jar, melon = (library.spec(n) for n in ("herbal_tea", "honey_jar", "melon"))
        cloud = item_cloud("melon", 500, library=library)  # its mesh: the same warning again
    # The upright tea box is laid on its largest face: 4 cm tall, not 16.
    assert tea.size[2] == pytest.approx(0.04, abs=1e-3) and max(tea.size[:2]) == pytest.approx(0.16, abs=1e-3)
    assert jar.size[2] == pytest.approx(0.1, abs=2e-3) or jar.size[2] == pytest.approx(0.07, abs=2e-3)
    assert melon.size[2] == pytest.approx(0.12, abs=5e-3)
    said = {Path(str(w.message).split(": ", 1)[0]).parts[-3]: str(w.message) for w in caught}
    assert "its texture file material_0.png is empty" in said["098_honey_jar"]
    assert "no UV coordinates, its texture file texture_map.png is missing" in said["097_melon"]
    assert (jar.hard, jar.stackable, melon.hard, tea.hard) == (True, False, False, False)
    assert cloud.rgb.shape == (500, 3) and int(cloud.rgb[:, 1].mean()) > int(cloud.rgb[:, 0].mean())
    assert cloud.xyz[:, 2].min() >= -1e-6  # bottom at the origin


def test_bad_catalogue_files_and_ycb_roots_say_what_is_wrong(user_items: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("items:\n  thing: {mesh: nowhere.obj, hard: true, stackable: false, mass: 1}\n")
    with pytest.raises(CatalogueFileError, match="does not exist"):
        load_catalogue_file(bad)
    bad.write_text("items:\n  thing: {mesh: nowhere.obj, mass: 1}\n")
    (tmp_path / "nowhere.obj").write_text("")
    with pytest.raises(CatalogueFileError, match="needs hard"):
        load_catalogue_file(bad)
    with pytest.raises(YCBFormatError, match="holds none of the catalogue's YCB folders"):
        ItemLibrary(ycb_root=user_items / "ycb" / "099_tea_box")  # not a YCB root: said, not ignored
    with pytest.raises(CatalogueFileError, match="needs its YCB folder 099_tea_box"):
        ItemLibrary.from_files(user_items / "catalogue.yaml").mesh("herbal_tea")  # no --ycb-root


def test_a_sim_builds_and_drops_the_users_items(user_items: Path) -> None:
    from pack_sim.packing_sim import PackingSim

    with pytest.warns(UserWarning):
        sim = PackingSim(n_points=2000, ycb_root=user_items / "ycb", catalogue=user_items / "catalogue.yaml")
        sim.reset(0, ["herbal_tea", "melon"], require_fit=True)
        outcome = sim.place("honey_jar", 0.1, 0.1)
    assert len(sim.item_states()) == 3 and outcome.inside_box


@pytest.mark.dds
def test_pack_cell_packs_an_order_of_the_users_items(user_items: Path, tmp_path: Path) -> None:
    import os

    env = dict(
        os.environ, ROS_DOMAIN_ID=str(10 + os.getpid() % 10), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"
    )
    res = subprocess.run(
        [sys.executable, "-m", "pack_cell.bringup", "--quiet", "--timeout", "300"]
        + ["--catalogue", str(user_items / "catalogue.yaml"), "--ycb-root", str(user_items / "ycb")]
        + ["--order", "herbal_tea,honey_jar,melon", "--order-id", "mine", "--report-dir", str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=360,
    )
    assert res.returncode in (0, 2), res.stdout[-3000:] + res.stderr[-3000:]
    report = json.loads((tmp_path / "mine" / "results.json").read_text())
    assert [i["item"] for i in report["items"]] == ["herbal_tea", "honey_jar", "melon"]
    assert sum(i["placed"] for i in report["items"]) >= 2, report["items"]


def test_generate_data_takes_the_users_items(user_items: Path, tmp_path: Path) -> None:
    """The catalogue's own items join the training items of a dataset (scenes and acting items)."""
    exe = Path(sys.executable).parent / "generate_data"
    res = subprocess.run(
        [str(exe), "--labels", "semantic", "--scenes", "4", "--trials", "2", "--shard-size", "2"]
        + ["--points", "1000", "--item-points", "500", "--no-progress", "--seed", "3"]
        + ["--catalogue", str(user_items / "catalogue.yaml"), "--ycb-root", str(user_items / "ycb")]
        + ["--out", str(tmp_path / "data")],
        capture_output=True,
        text=True,
        timeout=300,
        env={**__import__("os").environ, "PYTHONWARNINGS": "ignore"},
    )
    assert res.returncode == 0, res.stderr[-2000:]
    manifest = json.loads((tmp_path / "data" / "manifest.json").read_text())
    config = manifest["config"]
    assert {"herbal_tea", "honey_jar", "melon"} <= set(config["pool"])
    assert config["catalogue"].endswith("catalogue.yaml") and config["ycb_root"].endswith("ycb")
    assert len(list((tmp_path / "data").glob("shard_*.npz"))) == 2
