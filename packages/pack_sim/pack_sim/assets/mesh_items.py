"""Your own items from mesh files: a YAML catalogue of meshes with their hard/soft, stackable labels.

    items:
      honey_jar:
        mesh: meshes/honey_jar.glb     # OBJ, GLB/GLTF, PLY, STL...; relative to this file
        hard: true
        stackable: false
        mass: 0.45                     # kg
        friction: 0.6                  # optional
        pose: auto                     # optional: auto (most stable resting pose), as_is, or [rx, ry, rz] deg
        scale: 1.0                     # optional: metres per mesh unit
      cracker_box:                     # a catalogue item with your own model: a YCB download folder
        ycb: 003_cracker_box           # under --ycb-root: NNN_name/google_16k/textured.obj

Every command and node that takes items takes such a file (``--catalogue``, the ``catalogue``
parameter). Each mesh is put on its most stable resting pose (trimesh's stable poses: the one a
real drop most likely ends in) unless ``pose`` says otherwise, its bottom centre at the origin,
and its size is what the mesh measures in that pose. A texture that is missing or empty is
replaced by the material's colour (or a stated grey), with a warning naming the file: SAPIEN's
renderer shows texture maps only, so the colour becomes a one-colour texture.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import yaml
from PIL import Image

from pack_sim.assets.catalogue import CATALOGUE, ItemSpec

DEFAULT_COLOUR = (150, 150, 150)
"""The colour of a mesh whose texture cannot be read and whose material gives none."""

ITEM_KEYS = {"mesh", "ycb", "hard", "stackable", "mass", "friction", "pose", "scale"}


class CatalogueFileError(ValueError):
    """A catalogue file or one of its meshes that cannot be used; the message names the problem."""


def _pose(value: Any, where: str) -> str:
    if value in (None, "auto"):
        return "auto"
    if value == "as_is":
        return "as_is"
    if (
        isinstance(value, (list, tuple))
        and len(value) == 3
        and all(isinstance(v, (int, float)) for v in value)
    ):
        return ",".join(f"{float(v):g}" for v in value)
    raise CatalogueFileError(f"{where}: pose must be auto, as_is or [rx, ry, rz] degrees, got {value!r}")


def parse_catalogue(data: Any, base: Path, where: str = "catalogue") -> dict[str, ItemSpec]:
    """The items of a loaded catalogue document (paths relative to ``base``)."""
    if not isinstance(data, Mapping) or not isinstance(data.get("items"), Mapping) or not data["items"]:
        raise CatalogueFileError(f"{where}: expected a mapping 'items:' of item name -> entry")
    out: dict[str, ItemSpec] = {}
    for name, entry in data["items"].items():
        at = f"{where}: item {name!r}"
        if not isinstance(entry, Mapping):
            raise CatalogueFileError(f"{at}: expected a mapping")
        unknown = sorted(set(entry) - ITEM_KEYS)
        if unknown:
            raise CatalogueFileError(f"{at}: unknown key(s) {unknown}; known: {sorted(ITEM_KEYS)}")
        if ("mesh" in entry) == ("ycb" in entry):
            raise CatalogueFileError(f"{at}: give exactly one of mesh (a file) or ycb (a YCB folder name)")
        known = CATALOGUE.get(str(name))
        if "ycb" in entry:
            base_spec = known or ItemSpec(
                str(name), True, False, (0.0, 0.0, 0.0), 0.0, "mesh", (DEFAULT_COLOUR,)
            )
            spec = replace(base_spec, ycb_id=str(entry["ycb"]))
        else:
            path = (base / str(entry["mesh"])).resolve()
            if not path.is_file():
                raise CatalogueFileError(f"{at}: mesh file {path} does not exist")
            spec = ItemSpec(
                str(name), True, False, (0.0, 0.0, 0.0), 0.0, "mesh", (DEFAULT_COLOUR,), mesh_path=str(path)
            )
        for key in ("hard", "stackable"):
            if key in entry:
                if not isinstance(entry[key], bool):
                    raise CatalogueFileError(f"{at}: {key} must be true or false")
                spec = replace(spec, **{key: entry[key]})
            elif known is None:
                raise CatalogueFileError(
                    f"{at}: needs {key}: true or false (its class for the packing rules)"
                )
        for key in ("mass", "friction", "scale"):
            if key in entry:
                value = entry[key]
                if (
                    isinstance(value, bool)
                    or not isinstance(value, (int, float))
                    or not math.isfinite(value)
                    or value <= 0
                ):
                    raise CatalogueFileError(f"{at}: {key} must be a positive number, got {value!r}")
        if "mass" not in entry and known is None:
            raise CatalogueFileError(f"{at}: needs mass (kg)")
        spec = replace(
            spec,
            mass=float(entry.get("mass", spec.mass)),
            friction=float(entry.get("friction", spec.friction)),
            mesh_scale=float(entry.get("scale", 1.0)),
            mesh_pose=_pose(entry.get("pose"), at),
            novel=known.novel if known is not None else True,
        )
        out[str(name)] = spec
    return out


def load_catalogue_file(path: str | Path) -> dict[str, ItemSpec]:
    """The built-in catalogue with the file's items added (or overriding built-in ones)."""
    p = Path(path)
    if not p.is_file():
        raise CatalogueFileError(f"catalogue file {p} does not exist")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise CatalogueFileError(f"catalogue file {p} is not valid YAML: {exc}") from exc
    return {**CATALOGUE, **parse_catalogue(data, p.parent, str(p))}


def solid_texture(mesh: trimesh.Trimesh, rgb: tuple[int, int, int]) -> trimesh.Trimesh:
    """The mesh with a one-colour texture map (SAPIEN's renderer ignores vertex colours)."""
    image = Image.new("RGB", (4, 4), tuple(int(c) for c in rgb))
    uv = np.full((len(mesh.vertices), 2), 0.5)
    material = trimesh.visual.material.SimpleMaterial(image=image)
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=image, material=material)
    return mesh


def _material_colour(visual: Any) -> tuple[int, int, int] | None:
    material = getattr(visual, "material", None)
    for attr in ("main_color", "baseColorFactor", "diffuse"):
        colour = getattr(material, attr, None)
        if colour is not None and len(colour) >= 3:
            c = np.asarray(colour, float)[:3]
            return tuple(int(v) for v in (c * 255 if c.max() <= 1.0 else c).clip(0, 255))
    return None


def textured(mesh: trimesh.Trimesh, source: Path) -> trimesh.Trimesh:
    """The mesh with a usable texture: its own if it has one, else a one-colour texture (warned)."""
    visual = mesh.visual
    image = getattr(getattr(visual, "material", None), "image", None)
    has_uv = isinstance(visual, trimesh.visual.TextureVisuals) and visual.uv is not None
    if has_uv and image is not None and min(image.size) > 0:
        return mesh
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind in ("vertex", "face"):
        colour = tuple(int(v) for v in np.asarray(visual.vertex_colors)[:, :3].mean(axis=0))
        reason = "vertex colours only"
    else:
        colour = _material_colour(visual)
        reason = "a missing or empty texture"
    warnings.warn(
        f"{source}: {reason}; the item gets one colour, rgb {colour or DEFAULT_COLOUR}"
        + ("" if colour else " (a stated default: the material gives none)"),
        stacklevel=2,
    )
    return solid_texture(mesh, colour or DEFAULT_COLOUR)


def read_mesh(path: Path, error: type[ValueError] = CatalogueFileError) -> trimesh.Trimesh:
    """One triangle mesh from a file; a file that holds none raises ``error`` naming it."""
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many types for broken files
        raise error(f"mesh {path} cannot be read: {exc}") from exc
    mesh = loaded.to_mesh() if isinstance(loaded, trimesh.Scene) else loaded
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise error(f"mesh {path} holds no triangle mesh")
    return mesh


def rest_pose(mesh: trimesh.Trimesh, pose: str) -> np.ndarray:
    """The 4x4 transform that puts the mesh in its resting pose: the most probable stable pose
    (``auto``), none (``as_is``) or the given rotations about x, y, z (degrees)."""
    if pose == "as_is":
        return np.eye(4)
    if pose != "auto":
        from scipy.spatial.transform import Rotation

        m = np.eye(4)
        m[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in pose.split(",")], degrees=True).as_matrix()
        return m
    transforms, probabilities = trimesh.poses.compute_stable_poses(mesh.convex_hull, n_samples=1)
    return np.asarray(transforms[int(np.argmax(probabilities))]) if len(transforms) else np.eye(4)


def prepared_mesh(
    mesh: trimesh.Trimesh, source: Path, pose: str = "auto", scale: float = 1.0
) -> trimesh.Trimesh:
    """Scaled, textured, on its resting pose, bottom centre at the origin."""
    mesh = textured(mesh, source)
    if scale != 1.0:
        mesh.apply_scale(scale)
    mesh.apply_transform(rest_pose(mesh, pose))
    lo, hi = mesh.bounds
    mesh.apply_translation(-np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]))
    return mesh
