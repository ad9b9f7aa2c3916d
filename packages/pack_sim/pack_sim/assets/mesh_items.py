"""Your own items from mesh files: a YAML catalogue of meshes with their hard/soft, stackable labels.

    items:
      honey_jar:
        mesh: meshes/honey_jar.glb     # OBJ, GLB/GLTF, PLY, STL...; relative to this file
        hard: true
        stackable: false
        mass: 0.45                     # kg
        friction: 0.6                  # optional
        pose: auto                     # optional: auto (most stable resting pose), as_is, or [rx, ry, rz] deg
        upright: true                  # optional: with pose auto, keep the mesh's own up axis (cans, bottles)
        scale: 1.0                     # optional: metres per mesh unit
      cracker_box:                     # a catalogue item with your own model: a YCB download folder
        ycb: 003_cracker_box           # under --ycb-root: NNN_name/google_16k/textured.obj

Every command and node that takes items takes such a file (``--catalogue``, the ``catalogue``
parameter). Each mesh is put on its most stable resting pose (trimesh's stable poses: the one a
real drop most likely ends in; for a bottle or a tall can that is on its side) unless ``pose`` or
``upright`` says otherwise (a ``ycb:`` entry for a built-in item keeps that item's pose: the
built-in cans and bottles stand), its bottom centre at the origin, and its size is what the mesh
measures in that pose; the pose chosen and the size are logged. A mesh finer than ``MAX_FACES`` is simplified
to that many faces first, so that preparing it stays bounded. A texture that cannot be used is
replaced by the material's colour (or a stated grey), with a warning saying what is wrong: SAPIEN's
renderer shows texture maps only, so the colour becomes a one-colour texture.

A prepared mesh and its convex parts are cached in the asset folder (``meshes/``), keyed by the
bytes of the mesh and of the files it names and by the options that change the result, so each
mesh is prepared once, not in every process.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import logging
import math
import os
import re
import sys
import tempfile
import warnings
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import yaml
from PIL import Image

from pack_sim.assets.catalogue import CATALOGUE, ItemSpec
from pack_sim.assets.procedural_meshes import ItemMesh

DEFAULT_COLOUR = (150, 150, 150)
"""The colour of a mesh whose texture cannot be read and whose material gives none."""

MAX_FACES = 50_000
"""The most faces a mesh item keeps; a finer mesh (a scan of millions) is simplified to this many (see
simplified). YCB's google_16k scans stay as they are; a 2M-face mesh took 1.4 GB and about 100 s
to size and decompose, in every process, for detail far below the camera's resolution."""

DECOMPOSE_THRESHOLD = 0.08
"""CoACD's concavity threshold for a mesh item's convex parts."""
MAX_PARTS = 16
"""The most convex parts a mesh item's collision shape has."""

ITEM_KEYS = {"mesh", "ycb", "hard", "stackable", "mass", "friction", "pose", "upright", "scale"}

CACHE_FOLDER = "meshes"
"""Where in the asset folder prepared mesh items are cached."""

_log = logging.getLogger(__name__)


class CatalogueFileError(ValueError):
    """A catalogue file or one of its meshes that cannot be used; the message names the problem."""


def _pose(value: Any, upright: Any, where: str) -> str:
    if not isinstance(upright, bool):
        raise CatalogueFileError(f"{where}: upright must be true or false, got {upright!r}")
    if upright:
        if value not in (None, "auto"):
            raise CatalogueFileError(
                f"{where}: upright: true keeps the mesh's own up axis (with pose auto); pose {value!r} "
                "already fixes the orientation: give one of them"
            )
        return "upright"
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
            # a built-in item's scan keeps the built-in pose (a can or bottle stands) unless given
            mesh_pose=(
                known.mesh_pose
                if known is not None and "ycb" in entry and not {"pose", "upright"} & set(entry)
                else _pose(entry.get("pose"), entry.get("upright", False), at)
            ),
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


# How each text format names the files beside it (an OBJ its materials, a material its textures).
_REFERENCES = {
    ".obj": re.compile(rb"mtllib[ \t]+([^\r\n]+?)[ \t]*(?:\r?\n|$)"),  # a literal first: fast in 100 MB
    ".mtl": re.compile(rb"^[ \t]*(?:map_\w+|bump|disp|decal|refl|norm)[ \t].*?(\S+)[ \t]*\r?$", re.M),
    ".gltf": re.compile(rb'"uri"\s*:\s*"([^"]+)"'),
    ".ply": re.compile(rb"^comment[ \t]+TextureFile[ \t]+(.+?)[ \t]*\r?$", re.M),
}
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tga", ".tif", ".tiff", ".webp"}


def _head(path: Path) -> bytes:
    """The bytes a file's references are in: a PLY's header, all of any other text format."""
    if path.suffix.lower() != ".ply":
        return path.read_bytes()
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    return head[: head.find(b"end_header")]


def referenced_files(path: Path) -> list[Path]:
    """The files a mesh file names, and those they name (an OBJ's MTL and its texture maps); names
    that are not there are kept (a missing texture is part of what the mesh is)."""
    out: list[Path] = []
    todo = [path]
    while todo:
        current = todo.pop(0)
        pattern = _REFERENCES.get(current.suffix.lower())
        if pattern is None or not current.is_file():
            continue
        for match in pattern.findall(_head(current)):
            if match.startswith(b"data:"):  # an embedded buffer, already in the file's bytes
                continue
            ref = current.parent / match.decode("utf-8", "replace")
            if ref not in out and ref != path:
                out.append(ref)
                todo.append(ref)
    return out


@functools.lru_cache(maxsize=1024)
def _file_digest(path: Path, size: int, mtime_ns: int) -> bytes:
    """A file's sha256, once per process while its size and time stay (a 100 MB OBJ takes 0.3 s)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").digest()


def source_digest(path: Path) -> str:
    """The bytes of a mesh file and of the files it names: an edited mesh or texture is prepared anew."""
    h = hashlib.sha256()
    for p in [path, *referenced_files(path)]:
        h.update(p.name.encode() + b"\0")
        if p.is_file():
            st = p.stat()
            h.update(_file_digest(p.resolve(), st.st_size, st.st_mtime_ns))
        else:
            h.update(b"missing")
    return h.hexdigest()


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


def _texture_file_faults(source: Path) -> list[str]:
    """What is wrong with the texture files the mesh names (missing, empty or unreadable)."""
    faults = []
    for p in referenced_files(source):
        if p.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        if not p.is_file():
            faults.append(f"its texture file {p.name} is missing")
        elif p.stat().st_size == 0:
            faults.append(f"its texture file {p.name} is empty")
        else:
            try:
                with Image.open(p) as image:
                    image.verify()
            except Exception:  # PIL raises many types for broken images
                faults.append(f"its texture file {p.name} cannot be read as an image")
    return faults


def texture_faults(mesh: trimesh.Trimesh, source: Path) -> list[str]:
    """Why the mesh's own texture cannot be shown, in words; empty when it can."""
    visual = mesh.visual
    if isinstance(visual, trimesh.visual.ColorVisuals):
        if visual.kind in ("vertex", "face"):
            return [f"{visual.kind} colours only, no texture map"]
        return ["no texture, no colours"]
    uv = getattr(visual, "uv", None)
    material = getattr(visual, "material", None)
    pbr = isinstance(material, trimesh.visual.material.PBRMaterial)  # glTF's
    image = getattr(material, "baseColorTexture" if pbr else "image", None)
    faults = [] if uv is not None and len(uv) == len(mesh.vertices) else ["no UV coordinates"]
    if image is None:
        faults += _texture_file_faults(source) or ["no texture image"]
    elif min(image.size) == 0:
        faults.append("an empty texture image")
    return faults


def textured(mesh: trimesh.Trimesh, source: Path) -> tuple[trimesh.Trimesh, str]:
    """The mesh with a usable texture: its own if it has one, else a one-colour texture, and what
    the warning says (what is wrong and the colour given; empty when its own texture is used)."""
    faults = texture_faults(mesh, source)
    if not faults:
        if isinstance(mesh.visual.material, trimesh.visual.material.PBRMaterial):  # as OBJ export reads it
            mesh.visual.material = mesh.visual.material.to_simple()
        return mesh, ""
    visual = mesh.visual
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind in ("vertex", "face"):
        colour = tuple(int(v) for v in np.asarray(visual.vertex_colors)[:, :3].mean(axis=0))
    else:
        colour = _material_colour(visual)
    said = f"{', '.join(faults)}; the item gets one colour, rgb {colour or DEFAULT_COLOUR}"
    said += "" if colour else " (a stated default: the material gives none)"
    return solid_texture(mesh, colour or DEFAULT_COLOUR), said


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


def _decimated(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric decimation to ``max_faces`` (open3d), after vertex clustering to about four times as
    many where the mesh is finer still: quadric decimation alone took 32 s on a 2M-face mesh here,
    the two together 6 s. Non-manifold edges (clustering leaves many) stall the decimation above its
    target, so their triangles go first."""
    import open3d as o3d

    verbosity = o3d.utility.get_verbosity_level()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    try:
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(np.asarray(vertices, float)),
            o3d.utility.Vector3iVector(np.asarray(faces, np.int32)),
        )
        if len(faces) > 4 * max_faces:  # a cluster's vertices merge: about two faces per voxel of surface
            voxel = math.sqrt(2 * mesh.get_surface_area() / (4 * max_faces))
            mesh = mesh.simplify_vertex_clustering(voxel_size=voxel).remove_non_manifold_edges()
        small = mesh.simplify_quadric_decimation(target_number_of_triangles=max_faces)
        if len(small.triangles) > max_faces:
            small = mesh.remove_non_manifold_edges().simplify_quadric_decimation(max_faces)
        small.remove_unreferenced_vertices()
    finally:
        o3d.utility.set_verbosity_level(verbosity)
    return np.asarray(small.vertices), np.asarray(small.triangles)


def simplified(
    mesh: trimesh.Trimesh, source: Path, max_faces: int, error: type[ValueError] = CatalogueFileError
) -> trimesh.Trimesh:
    """At most ``max_faces`` faces, each new vertex taking the texture coordinates of the nearest
    original one. A mesh that cannot be brought under the limit raises ``error`` naming it."""
    if len(mesh.faces) <= max_faces:
        return mesh
    from scipy.spatial import cKDTree

    vertices, faces = _decimated(mesh.vertices, mesh.faces, max_faces)
    if len(faces) == 0 or len(faces) > max_faces:
        raise error(
            f"mesh {source} has {len(mesh.faces)} faces, over the limit of {max_faces} (MAX_FACES), "
            f"and simplifying it gave {len(faces)}: simplify it yourself"
        )
    uv = np.asarray(mesh.visual.uv)[cKDTree(mesh.vertices).query(vertices)[1]]
    visual = trimesh.visual.TextureVisuals(uv=uv, material=mesh.visual.material)
    return trimesh.Trimesh(vertices, faces, visual=visual, process=False)


def own_up_axis(source: Path) -> np.ndarray:
    """The mesh file's own up axis: +y in glTF (the format says so), +z in the others."""
    return np.array([0.0, 1.0, 0.0] if source.suffix.lower() in (".glb", ".gltf") else [0.0, 0.0, 1.0])


def _rotation(euler_deg: list[float]) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("xyz", euler_deg, degrees=True).as_matrix()
    return m


def rest_pose(mesh: trimesh.Trimesh, pose: str, up: np.ndarray) -> tuple[np.ndarray, str]:
    """The 4x4 transform that puts the mesh in its resting pose, and how it was chosen: the most
    probable stable pose (``auto``), the mesh's own ``up`` axis up (``upright``), none (``as_is``)
    or the given rotations about x, y, z (degrees)."""
    if pose == "as_is":
        return np.eye(4), "pose as_is"
    if pose == "upright":
        return _rotation([90.0, 0.0, 0.0] if up[1] > 0.5 else [0.0, 0.0, 0.0]), "upright"
    if pose != "auto":
        return _rotation([float(v) for v in pose.split(",")]), f"pose [{pose.replace(',', ', ')}] deg"
    transforms, probabilities = trimesh.poses.compute_stable_poses(mesh.convex_hull, n_samples=1)
    if not len(transforms):
        return np.eye(4), "pose auto: no stable pose found, kept as in the file"
    best = int(np.argmax(probabilities))
    how = f"the most stable of {len(transforms)} resting poses (probability {probabilities[best]:.2f})"
    return np.asarray(transforms[best]), f"pose auto: {how}"


def pose_in_words(transform: np.ndarray, up: np.ndarray, hint: bool) -> str:
    """Which of the mesh's axes ends up pointing up, and the ``pose`` angles that give the same; with
    ``hint``, a mesh laid down says how to keep it standing."""
    from scipy.spatial.transform import Rotation

    rotation = transform[:3, :3]
    mesh_up = rotation.T @ np.array([0.0, 0.0, 1.0])  # the mesh's direction that now points up
    k = int(np.argmax(np.abs(mesh_up)))
    tilt = math.degrees(math.acos(min(1.0, abs(mesh_up[k]))))
    words = f"the mesh's {'+' if mesh_up[k] > 0 else '-'}{'xyz'[k]} axis up"
    if tilt >= 1:
        words += f" (tilted {tilt:.0f} deg)"
    angles = ", ".join(f"{a:g}" for a in np.round(Rotation.from_matrix(rotation).as_euler("xyz", True), 1))
    words += f", as pose: [{angles}]"
    if hint and mesh_up @ up < 0.99:
        words += f"; not its own up axis ({'+y' if up[1] > 0.5 else '+z'}): upright: true keeps that one up"
    return words


@dataclass(frozen=True)
class PreparedMesh:
    """A mesh item's visual mesh on its resting pose, with what preparing it found (told again when it
    comes from the cache)."""

    mesh: trimesh.Trimesh
    pose: str  # the pose chosen, in words
    warning: str  # why the texture became one colour (without the file: a cache serves copies); ""


def prepared_mesh(
    mesh: trimesh.Trimesh,
    source: Path,
    pose: str,
    scale: float,
    max_faces: int = MAX_FACES,
    error: type[ValueError] = CatalogueFileError,
) -> PreparedMesh:
    """Textured, at most ``max_faces`` faces, scaled, on its resting pose, bottom centre at the origin."""
    mesh, warning = textured(mesh, source)
    mesh = simplified(mesh, source, max_faces, error)
    if scale != 1.0:
        mesh.apply_scale(scale)
    up = own_up_axis(source)
    transform, how = rest_pose(mesh, pose, up)
    mesh.apply_transform(transform)
    lo, hi = mesh.bounds
    mesh.apply_translation(-np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]))
    return PreparedMesh(mesh, f"{how}, {pose_in_words(transform, up, pose == 'auto')}", warning)


def _code_version() -> str:
    """This module's source: a change to how meshes are prepared prepares them anew."""
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:12]


def mesh_cache_key(path: Path, pose: str, scale: float, max_faces: int = MAX_FACES) -> str:
    """What a prepared mesh depends on: the file's bytes (and those of its materials and textures),
    the pose, the scale, the face limit and this code."""
    options = f"{source_digest(path)}|{pose}|{scale!r}|{max_faces}|{_code_version()}"
    return hashlib.sha256(options.encode()).hexdigest()[:16]


def _write_atomically(path: Path, **arrays: np.ndarray) -> None:
    """An npz written to a temporary file, then renamed: a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes files private; a cache may be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _read_cached(path: Path | None) -> dict[str, np.ndarray] | None:
    """A cached npz's arrays, or None when there is none (or it is unreadable: it is made anew)."""
    if path is None:
        return None
    try:
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None


def _save_prepared(path: Path, prepared: PreparedMesh) -> None:
    visual = prepared.mesh.visual
    material = visual.material  # a SimpleMaterial (see textured)
    image = material.image
    mode = "RGBA" if image.mode in ("RGBA", "LA", "PA") or "transparency" in image.info else "RGB"
    _write_atomically(
        path,
        vertices=np.asarray(prepared.mesh.vertices),
        faces=np.asarray(prepared.mesh.faces),
        uv=np.asarray(visual.uv),
        image=np.asarray(image.convert(mode)),
        diffuse=np.asarray(material.diffuse),
        pose=np.array(prepared.pose),
        warning=np.array(prepared.warning),
    )


def _load_prepared(data: dict[str, np.ndarray]) -> PreparedMesh:
    material = trimesh.visual.material.SimpleMaterial(
        image=Image.fromarray(data["image"]), diffuse=data["diffuse"]
    )
    visual = trimesh.visual.TextureVisuals(uv=data["uv"], material=material)
    mesh = trimesh.Trimesh(data["vertices"], data["faces"], visual=visual, process=False)
    return PreparedMesh(mesh, str(data["pose"]), str(data["warning"]))


@functools.cache
def _tell(message: str) -> None:
    """A note that must not vanish, once per process: logged where the program set logging up, else
    on stderr."""
    if _log.hasHandlers():
        _log.info(message)
    else:
        print(f"pack_sim: {message}", file=sys.stderr)


def _cache_file(cache_dir: Path | None, path: Path, key: str, suffix: str) -> Path | None:
    return None if cache_dir is None else cache_dir / CACHE_FOLDER / f"{path.stem}-{key}{suffix}"


def _prepared_visual(
    path: Path, pose: str, scale: float, cache_file: Path | None, error: type[ValueError]
) -> trimesh.Trimesh:
    data = _read_cached(cache_file)
    if data is not None:
        prepared = _load_prepared(data)
    else:
        prepared = prepared_mesh(read_mesh(path, error), path, pose, scale, error=error)
        if cache_file is not None:
            _save_prepared(cache_file, prepared)
    if prepared.warning:  # from this line, whoever asks: Python's default filter shows it once
        warnings.warn(f"{path}: {prepared.warning}", stacklevel=1)
    size = " x ".join(f"{1000 * e:.0f}" for e in prepared.mesh.extents)
    _tell(f"{path}: {prepared.pose}; size {size} mm")
    return prepared.mesh


def prepared_visual(
    path: Path, pose: str, scale: float, cache_dir: Path | None, error: type[ValueError] = CatalogueFileError
) -> trimesh.Trimesh:
    """The mesh item's visual mesh on its resting pose: enough for its size, no collision parts;
    from the cache in ``cache_dir`` when prepared before. The pose and size are logged."""
    key = mesh_cache_key(path, pose, scale)
    return _prepared_visual(path, pose, scale, _cache_file(cache_dir, path, key, ".npz"), error)


def convex_decomposition(
    mesh: trimesh.Trimesh, threshold: float = DECOMPOSE_THRESHOLD, max_parts: int = MAX_PARTS
) -> list[np.ndarray]:
    """Approximate convex decomposition with CoACD; returns each part's vertices."""
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        threshold=threshold,
        max_convex_hull=max_parts,
        seed=0,
    )
    return [np.asarray(v, dtype=float) for v, _f in parts if len(v) >= 4]


def _collision_parts(
    mesh: trimesh.Trimesh, cache_file: Path | None, threshold: float, max_parts: int
) -> list[np.ndarray]:
    data = _read_cached(cache_file)
    if data is not None:
        return np.split(data["points"], np.cumsum(data["counts"])[:-1])
    parts = convex_decomposition(mesh, threshold, max_parts)
    if cache_file is not None:
        points = np.concatenate(parts) if parts else np.zeros((0, 3))
        _write_atomically(cache_file, points=points, counts=np.array([len(p) for p in parts]))
    return parts


def load_mesh_item(
    name: str,
    path: Path,
    pose: str,
    scale: float,
    cache_dir: Path | None,
    error: type[ValueError] = CatalogueFileError,
    threshold: float = DECOMPOSE_THRESHOLD,
    max_parts: int = MAX_PARTS,
) -> ItemMesh:
    """A mesh file as an ItemMesh, prepared and decomposed into convex parts once per mesh and
    options; every later process reads both from the cache in ``cache_dir`` (None: no cache)."""
    key = mesh_cache_key(path, pose, scale)
    visual = _prepared_visual(path, pose, scale, _cache_file(cache_dir, path, key, ".npz"), error)
    decomposition = f"{key}|{threshold!r}|{max_parts}|coacd {importlib.metadata.version('coacd')}"
    parts_key = hashlib.sha256(decomposition.encode()).hexdigest()[:16]
    parts = _collision_parts(
        visual, _cache_file(cache_dir, path, parts_key, ".parts.npz"), threshold, max_parts
    )
    return ItemMesh(name, visual, parts)
