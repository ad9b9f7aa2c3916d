"""Procedural item meshes: sized like the catalogue, textured (SAPIEN renders textures, not vertex
colours), bottom centre at the origin, and convex-decomposed where the shape is not convex."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pack_sim.assets.catalogue import CATALOGUE
from pack_sim.assets.item_cloud import item_cloud
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.assets.procedural_meshes import generate_item_mesh


@pytest.mark.parametrize("name", sorted(CATALOGUE))
def test_mesh_fits_catalogue_size_with_texture(name):
    spec = CATALOGUE[name]
    mesh = generate_item_mesh(spec)
    np.testing.assert_allclose(mesh.extents, spec.size, atol=1e-6)
    lo, hi = mesh.visual.bounds
    np.testing.assert_allclose([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], 0, atol=1e-6)
    assert isinstance(mesh.visual.visual, trimesh.visual.TextureVisuals)
    assert mesh.visual.visual.uv.shape == (len(mesh.visual.vertices), 2)
    assert mesh.visual.visual.material.image is not None
    assert mesh.visual.volume > 0  # outward normals
    hull_volume = sum(trimesh.convex.convex_hull(p).volume for p in mesh.collision_parts)
    assert hull_volume == pytest.approx(mesh.visual.volume, rel=0.08)


def test_nonconvex_items_get_several_convex_parts():
    for name in ("banana", "bleach_cleanser", "cleanser_bottle", "pear"):
        assert len(generate_item_mesh(CATALOGUE[name]).collision_parts) > 1, name
    banana = generate_item_mesh(CATALOGUE["banana"])
    one_hull = trimesh.convex.convex_hull(banana.visual.vertices).volume
    assert one_hull > 1.15 * banana.visual.volume  # one hull would fill the curve (parts: ~1.01)


def test_item_cloud_is_complete_coloured_and_bottom_centred():
    cloud = item_cloud("apple", 10000, seed=1)
    assert cloud.xyz.shape == (10000, 3) and cloud.rgb.shape == (10000, 3) and cloud.rgb.dtype == np.uint8
    assert cloud.xyz[:, 2].min() >= -1e-6 and cloud.xyz[:, 2].max() == pytest.approx(0.072, abs=1e-3)
    assert abs(cloud.xyz[:, 0].mean()) < 3e-3 and abs(cloud.xyz[:, 1].mean()) < 3e-3
    red = cloud.rgb.astype(int)
    assert np.median(red[:, 0] - red[:, 1]) > 60  # a red apple, colours read from the texture
    again = item_cloud("apple", 10000, seed=1)
    np.testing.assert_array_equal(cloud.xyz, again.xyz)


def test_assets_are_written_once_and_complete(tmp_path):
    lib = ItemLibrary(asset_dir=tmp_path)
    asset = lib.asset("banana")
    assert asset.visual_path.is_file() and (asset.visual_path.parent / "done").is_file()
    assert len(asset.collision_paths) == len(lib.mesh("banana").collision_parts)
    assert any(p.suffix == ".png" for p in asset.visual_path.parent.iterdir())
    again = ItemLibrary(asset_dir=tmp_path).asset("banana")
    assert again.visual_path == asset.visual_path
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries left
