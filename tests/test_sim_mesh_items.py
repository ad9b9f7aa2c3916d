"""Mesh items from your own files: preparation bounded by a face limit, each mesh prepared once and
cached across processes, cans and bottles kept standing with ``upright: true``, the pose chosen
logged, and texture warnings that say what is wrong. No SAPIEN: the meshes are made here."""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from pack_sim.assets.catalogue import CATALOGUE
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.assets.mesh_items import (
    CACHE_FOLDER,
    MAX_FACES,
    CatalogueFileError,
    mesh_cache_key,
    parse_catalogue,
    prepared_visual,
    simplified,
)
from pack_sim.assets.procedural_meshes import generate_item_mesh, grid_mesh

RED = (200, 30, 30)


def _noisy_ellipsoid(n: int, radii: tuple[float, float, float] = (0.04, 0.03, 0.09)) -> trimesh.Trimesh:
    """About 2 n^2 faces of a scan-like (noisy) ellipsoid, UV-mapped onto a red texture."""
    t, p = np.meshgrid(np.linspace(0, np.pi, n + 1), np.linspace(0, 2 * np.pi, n + 1), indexing="ij")
    r = 1 + np.random.default_rng(0).normal(0, 0.002, t.shape)
    xyz = np.stack(
        [radii[0] * np.sin(t) * np.cos(p), radii[1] * np.sin(t) * np.sin(p), radii[2] * np.cos(t)], -1
    )
    vertices, faces, uv = grid_mesh(xyz * r[..., None])
    visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.new("RGB", (8, 8), RED))
    return trimesh.Trimesh(vertices, faces, visual=visual, process=False)


def _l_prism(path: Path) -> Path:
    """A non-convex L-shaped prism (8 x 8 x 4 cm), textured: CoACD gives it several parts."""
    outline = [(0.02, 0.02), (0.02, 0.08), (0.0, 0.08), (0.0, 0.0), (0.08, 0.0), (0.08, 0.02)]  # reflex first
    n = len(outline)
    vertices = [(x, y, z) for z in (0.0, 0.04) for x, y in outline]
    faces = [(0, k + 1, k) for k in range(1, n - 1)] + [(n, n + k, n + k + 1) for k in range(1, n - 1)]
    for a in range(n):  # the side walls
        b = (a + 1) % n
        faces += [(a, b, b + n), (a, b + n, a + n)]
    uv = np.array(vertices)[:, :2] / 0.08
    visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.new("RGB", (8, 8), RED))
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(vertices, faces, visual=visual, process=False).export(path)
    return path


def _library(tmp_path: Path, items: dict[str, dict]) -> ItemLibrary:
    """A library of the given catalogue entries (mass and labels filled in), its own asset folder."""
    entries = {n: {"hard": True, "stackable": False, "mass": 0.3, **e} for n, e in items.items()}
    return ItemLibrary(parse_catalogue({"items": entries}, tmp_path), asset_dir=tmp_path / "assets")


def test_a_mesh_over_the_face_limit_is_simplified_and_sized_without_its_collision_parts(
    tmp_path: Path,
) -> None:
    fine = _noisy_ellipsoid(480)  # 460k faces: vertex clustering, then quadric decimation
    assert len(fine.faces) > 4 * MAX_FACES
    fine.export(tmp_path / "scan.glb")
    library = _library(tmp_path, {"scan": {"mesh": "scan.glb"}})
    t0 = time.perf_counter()
    size = library.spec("scan").size
    print(f"\n{len(fine.faces)} faces: size learnt in {time.perf_counter() - t0:.1f} s")
    np.testing.assert_allclose(sorted(size), sorted(fine.extents), atol=1.5e-3)
    cached = list((tmp_path / "assets" / CACHE_FOLDER).iterdir())
    assert len(cached) == 1 and not cached[0].name.endswith(".parts.npz")  # no decomposition for a size
    visual = prepared_visual(tmp_path / "scan.glb", "auto", 1.0, tmp_path / "assets")
    assert 0.9 * MAX_FACES <= len(visual.faces) <= MAX_FACES
    _points, _faces, colours = trimesh.sample.sample_surface(visual, 200, sample_color=True, seed=0)
    assert np.abs(colours[:, :3].astype(int) - RED).max() <= 2  # texture coordinates carried over


def test_a_mesh_decimation_cannot_bring_under_the_limit_is_an_error_naming_it(tmp_path: Path) -> None:
    mesh = trimesh.creation.icosphere(subdivisions=3)
    mesh.visual = trimesh.visual.TextureVisuals(uv=np.zeros((len(mesh.vertices), 2)))
    with pytest.raises(
        CatalogueFileError, match=r"scan.obj has 1280 faces, over the limit of 1 \(MAX_FACES\)"
    ):
        simplified(mesh, tmp_path / "scan.obj", 1)


_PREPARE = """
import json, sys, time
from pathlib import Path
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.assets.mesh_items import parse_catalogue
root = Path(sys.argv[1])
entries = {"ell": {"mesh": "ell.obj", "hard": True, "stackable": True, "mass": 0.2}}
library = ItemLibrary(parse_catalogue({"items": entries}, root), asset_dir=root / "assets")
cached_before = sorted(p.name for p in (root / "assets" / "meshes").glob("*.npz"))
t0 = time.perf_counter()
mesh = library.mesh("ell")
print(json.dumps({"s": time.perf_counter() - t0, "parts": len(mesh.collision_parts),
                  "size": [float(e) for e in mesh.extents], "cached_before": cached_before}))
"""


def _prepare_in_a_new_process(root: Path) -> dict:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    res = subprocess.run(
        [sys.executable, "-c", _PREPARE, str(root)], capture_output=True, text=True, timeout=300, env=env
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_a_second_process_gets_the_mesh_item_from_the_cache(tmp_path: Path) -> None:
    _l_prism(tmp_path / "ell.obj")
    first = _prepare_in_a_new_process(tmp_path)
    files = {p: p.stat().st_mtime_ns for p in (tmp_path / "assets" / CACHE_FOLDER).glob("*.npz")}
    second = _prepare_in_a_new_process(tmp_path)
    print(f"\nmesh item: first process {first['s']:.2f} s, second {second['s']:.3f} s (from the cache)")
    assert first["cached_before"] == [] and sorted(p.name for p in files) == second["cached_before"]
    assert sorted(p.name.endswith(".parts.npz") for p in files) == [False, True]  # the mesh, its parts
    assert {p: p.stat().st_mtime_ns for p in files} == files  # read, not written again
    assert second["parts"] == first["parts"] >= 2 and second["size"] == first["size"]
    assert second["s"] < first["s"]
    assert not [p for p in (tmp_path / "assets" / CACHE_FOLDER).iterdir() if p.name.startswith(".")]


def test_the_cache_is_keyed_by_the_files_content_and_the_options(tmp_path: Path) -> None:
    mesh = _l_prism(tmp_path / "a" / "ell.obj")
    key = mesh_cache_key(mesh, "auto", 1.0)
    copy = tmp_path / "b"
    shutil.copytree(mesh.parent, copy)
    assert mesh_cache_key(copy / "ell.obj", "auto", 1.0) == key  # the same bytes elsewhere
    os.utime(mesh, ns=(0, 0))
    assert mesh_cache_key(mesh, "auto", 1.0) == key  # a touch is no edit
    assert len({key, mesh_cache_key(mesh, "upright", 1.0), mesh_cache_key(mesh, "auto", 0.5)}) == 3
    texture = next(mesh.parent.glob("*.png"))  # named by the OBJ's material
    Image.new("RGB", (8, 8), (0, 0, 255)).save(texture)
    assert mesh_cache_key(mesh, "auto", 1.0) != key


def test_a_broken_cache_file_is_prepared_anew(tmp_path: Path) -> None:
    mesh = _l_prism(tmp_path / "ell.obj")
    size = prepared_visual(mesh, "as_is", 1.0, tmp_path / "assets").extents
    (cached,) = (tmp_path / "assets" / CACHE_FOLDER).iterdir()
    cached.write_bytes(b"not an npz")
    np.testing.assert_allclose(prepared_visual(mesh, "as_is", 1.0, tmp_path / "assets").extents, size)
    assert np.load(cached)["faces"].shape[1] == 3


def _bottle(path: Path, y_up: bool = False) -> Path:
    """The generated bleach bottle (98 x 65 x 250 mm), standing on +z (on +y: glTF's convention)."""
    mesh = generate_item_mesh(CATALOGUE["bleach_cleanser"]).visual.copy()
    if y_up:
        mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    mesh.export(path)
    return path


def test_pose_auto_lays_a_bottle_down_and_says_so_upright_keeps_it_standing(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    _bottle(tmp_path / "bottle.obj")
    _bottle(tmp_path / "bottle.glb", y_up=True)
    library = _library(
        tmp_path,
        {
            "lying": {"mesh": "bottle.obj"},
            "standing": {"mesh": "bottle.obj", "upright": True},
            "standing_gltf": {"mesh": "bottle.glb", "upright": True},
        },
    )
    with caplog.at_level(logging.INFO, logger="pack_sim.assets.mesh_items"):
        lying, standing, gltf = (library.spec(n).size for n in ("lying", "standing", "standing_gltf"))
    assert lying[2] == pytest.approx(0.065, abs=2e-3) and max(lying) == pytest.approx(0.25, abs=2e-3)
    np.testing.assert_allclose(standing, (0.098, 0.065, 0.25), atol=1e-3)
    np.testing.assert_allclose(gltf, standing, atol=1e-6)
    said = [r.getMessage() for r in caplog.records]
    assert len(said) == 3 and all(str(tmp_path) in s for s in said)
    assert "pose auto: the most stable of" in said[0] and "upright: true keeps that one up" in said[0]
    assert f"size {1000 * lying[0]:.0f} x {1000 * lying[1]:.0f} x {1000 * lying[2]:.0f} mm" in said[0]
    assert "upright, the mesh's +z axis up" in said[1] and "size 98 x 65 x 250 mm" in said[1]
    assert "upright, the mesh's +y axis up" in said[2]


def test_upright_with_a_fixed_pose_is_refused(tmp_path: Path) -> None:
    _bottle(tmp_path / "bottle.obj")
    with pytest.raises(CatalogueFileError, match="upright: true keeps the mesh's own up axis"):
        _library(tmp_path, {"b": {"mesh": "bottle.obj", "upright": True, "pose": [90, 0, 0]}})
    with pytest.raises(CatalogueFileError, match="upright must be true or false"):
        _library(tmp_path, {"b": {"mesh": "bottle.obj", "upright": "yes"}})


def _obj_with_material(folder: Path, map_kd: str, uv: bool) -> Path:
    """A box OBJ whose material names ``map_kd`` as its texture, with or without UV coordinates."""
    folder.mkdir(parents=True)
    box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    lines = ["mtllib box.mtl", "usemtl box"] + [f"v {x} {y} {z}" for x, y, z in box.vertices]
    lines += ["vt 0.5 0.5"] if uv else []
    lines += ["f " + " ".join(f"{v + 1}/1" if uv else f"{v + 1}" for v in face) for face in box.faces]
    (folder / "box.obj").write_text("\n".join(lines) + "\n")
    (folder / "box.mtl").write_text(f"newmtl box\nKd 0.2 0.4 0.8\nmap_Kd {map_kd}\n")
    return folder / "box.obj"


def test_texture_warnings_say_what_is_wrong(tmp_path: Path) -> None:
    no_uv = _obj_with_material(tmp_path / "no_uv", "box.png", uv=False)
    Image.new("RGB", (8, 8), RED).save(no_uv.parent / "box.png")  # a good texture, nothing to map it with
    missing = _obj_with_material(tmp_path / "missing", "box.png", uv=True)
    empty = _obj_with_material(tmp_path / "empty", "box.png", uv=True)
    (empty.parent / "box.png").write_bytes(b"")
    broken = _obj_with_material(tmp_path / "broken", "box.png", uv=True)
    (broken.parent / "box.png").write_bytes(b"not a png")
    painted = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    painted.visual.vertex_colors = (*RED, 255)
    painted.export(tmp_path / "painted.ply")
    expected = {
        no_uv: "no UV coordinates; the item gets one colour, rgb (51, 102, 204)",
        missing: "its texture file box.png is missing; the item gets one colour",
        empty: "its texture file box.png is empty; the item gets one colour",
        broken: "its texture file box.png cannot be read as an image; the item gets one colour",
        tmp_path / "painted.ply": "vertex colours only, no texture map; the item gets one colour, rgb (200,",
    }
    for path, says in expected.items():
        with pytest.warns(UserWarning) as caught:
            prepared_visual(path, "as_is", 1.0, None)
        assert len(caught) == 1 and str(caught[0].message).startswith(f"{path}: {says}"), caught[0].message
