"""Loader for real YCB object models in the standard download layout.

    <ycb_root>/NNN_name/google_16k/textured.obj (+ textured.mtl) + texture_map.png

The scans are non-convex, so their collision geometry is a CoACD convex decomposition (cached by the
item library's asset folder), not one hull. Colours come from the texture map.
"""

from __future__ import annotations

from pathlib import Path

from pack_sim.assets.mesh_items import (  # noqa: F401 - convex_decomposition: re-exported
    DECOMPOSE_THRESHOLD,
    MAX_PARTS,
    convex_decomposition,
    load_mesh_item,
)
from pack_sim.assets.procedural_meshes import ItemMesh


class YCBFormatError(ValueError):
    """A YCB folder that does not follow the standard layout or whose mesh cannot be used."""


def ycb_mesh_paths(folder: str | Path) -> tuple[Path, Path]:
    """The textured OBJ and texture image of one YCB object folder; the OBJ must exist (a missing
    texture is replaced by one colour, with a warning, when the mesh is loaded)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise YCBFormatError(f"YCB folder {folder} does not exist")
    obj = folder / "google_16k" / "textured.obj"
    tex = folder / "google_16k" / "texture_map.png"
    if not obj.is_file():
        raise YCBFormatError(
            f"YCB folder {folder}: missing {obj.relative_to(folder)} "
            "(expected NNN_name/google_16k/textured.obj + texture_map.png)"
        )
    return obj, tex


def load_ycb_mesh(
    folder: str | Path,
    name: str,
    decompose_threshold: float = DECOMPOSE_THRESHOLD,
    max_parts: int = MAX_PARTS,
    pose: str = "auto",
    scale: float = 1.0,
    cache_dir: Path | None = None,
) -> ItemMesh:
    """Load a YCB object as an ItemMesh: on its resting pose, bottom centre at the origin, convex
    parts from CoACD; prepared once and cached in ``cache_dir`` when given."""
    obj, _tex = ycb_mesh_paths(folder)
    return load_mesh_item(name, obj, pose, scale, cache_dir, YCBFormatError, decompose_threshold, max_parts)
