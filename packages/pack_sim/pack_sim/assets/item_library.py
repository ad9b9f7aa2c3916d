"""Where item geometry comes from: the procedural generator, or real YCB models when a user has them.

The library hands out an ItemMesh (for item clouds) and an ItemAsset (mesh files SAPIEN loads) per
catalogue item. Asset files are written once into a cache folder keyed by the generator's source,
atomically (temporary folder, then rename), so parallel workers never see a half-written asset.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

from pack_sim.assets import procedural_meshes, textures
from pack_sim.assets.catalogue import CATALOGUE, ItemSpec, get_item
from pack_sim.assets.procedural_meshes import ItemMesh


@dataclass(frozen=True)
class ItemAsset:
    """Files SAPIEN builds an actor from, plus what the world needs to size and weigh it."""

    name: str
    visual_path: Path
    collision_paths: tuple[Path, ...]
    extents: tuple[float, float, float]
    collision_volume: float


def default_asset_dir() -> Path:
    env = os.environ.get("PACK_SIM_ASSET_DIR")
    return Path(env) if env else Path.home() / ".cache" / "pack_sim" / "assets"


def _generator_version() -> str:
    h = hashlib.sha256()
    for mod in (procedural_meshes, textures):
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:12]


def _files_digest(folder: Path, recursive: bool = True) -> str:
    """Sizes and times of the files of a mesh (its folder, or the files beside it): an edited mesh
    or texture gets a new cached asset."""
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*") if recursive else folder.iterdir()):
        if p.is_file():
            st = p.stat()
            h.update(f"{p.relative_to(folder)}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:12]


MIN_EXTENT = 0.001
"""m: an item thinner than this in any direction is refused (its simulation divides by its size)."""


class ItemLibrary:
    """Meshes and SAPIEN assets for catalogue items, from YCB models when configured, else generated."""

    def __init__(
        self,
        catalogue: dict[str, ItemSpec] | None = None,
        ycb_root: str | Path | None = None,
        asset_dir: str | Path | None = None,
    ) -> None:
        self.catalogue = dict(CATALOGUE if catalogue is None else catalogue)
        self.ycb_root = Path(ycb_root) if ycb_root else None
        if self.ycb_root is not None:
            self._check_ycb_root(self.ycb_root)
        self.asset_dir = Path(asset_dir) if asset_dir else default_asset_dir()
        self._meshes: dict[str, ItemMesh] = {}
        self._assets: dict[str, ItemAsset] = {}
        self._specs: dict[str, ItemSpec] = {}  # a variant's spec is derived anew on every lookup

    @classmethod
    def from_files(
        cls, catalogue_file: str | Path | None = None, ycb_root: str | Path | None = None
    ) -> ItemLibrary:
        """The built-in catalogue, plus the items of a catalogue file (your own meshes), if given."""
        from pack_sim.assets.mesh_items import load_catalogue_file

        catalogue = load_catalogue_file(catalogue_file) if catalogue_file else None
        return cls(catalogue, ycb_root)

    def _check_ycb_root(self, root: Path) -> None:
        """A YCB root in a layout the loader does not know would silently give procedural items."""
        from pack_sim.assets.ycb import YCBFormatError

        if not root.is_dir():
            raise YCBFormatError(f"YCB root {root} does not exist or is not a folder")
        wanted = sorted({s.ycb_id for s in self.catalogue.values() if s.ycb_id})
        if not any((root / w).is_dir() for w in wanted):
            raise YCBFormatError(
                f"YCB root {root} holds none of the catalogue's YCB folders (expected e.g. "
                f"{root / wanted[0] / 'google_16k' / 'textured.obj'}; known: {', '.join(wanted)})"
            )

    def spec(self, name: str) -> ItemSpec:
        """The catalogue entry; for a mesh (a YCB model or your own file) its size is what the mesh
        measures in its resting pose. Looked up once per name (a trial asks many times)."""
        if name in self._specs:
            return self._specs[name]
        spec = get_item(name, self.catalogue)
        source = self._mesh_file(spec)
        if source is not None:  # the prepared mesh alone: its collision parts are not needed for a size
            from pack_sim.assets.mesh_items import prepared_visual

            visual = prepared_visual(source[0], spec.mesh_pose, spec.mesh_scale, self.asset_dir, source[1])
            spec = replace(spec, size=tuple(float(e) for e in visual.extents))
        if min(spec.size) < MIN_EXTENT:
            raise ValueError(
                f"item {name!r} measures {' x '.join(f'{v:.3g}' for v in spec.size)} m: smaller than"
                f" {MIN_EXTENT * 1000:.0f} mm across (a mesh in mm needs scale 0.001, one in m scale 1)"
            )
        self._specs[name] = spec
        return spec

    def mesh(self, name: str) -> ItemMesh:
        if name not in self._meshes:
            spec = get_item(name, self.catalogue)
            source = self._mesh_file(spec)
            if source is not None:
                from pack_sim.assets.mesh_items import load_mesh_item  # coacd is only needed on this path

                path, error = source
                self._meshes[name] = load_mesh_item(
                    name, path, spec.mesh_pose, spec.mesh_scale, self.asset_dir, error
                )
            elif spec.shape == "mesh":  # a catalogue file's YCB item whose folder is not there
                from pack_sim.assets.mesh_items import CatalogueFileError

                where = f"under {self.ycb_root}" if self.ycb_root else "(no YCB root given: --ycb-root)"
                raise CatalogueFileError(f"item {name!r} needs its YCB folder {spec.ycb_id} {where}")
            else:
                self._meshes[name] = procedural_meshes.generate_item_mesh(spec)
        return self._meshes[name]

    def visual_bounds(self, name: str) -> np.ndarray:
        """(2, 3) bounds of the item's visual mesh in its actor frame: what a camera can see of it."""
        return np.asarray(self.mesh(name).visual.bounds, dtype=float)

    def _mesh_file(self, spec: ItemSpec) -> tuple[Path, type[ValueError]] | None:
        """The mesh file of a YCB model or of your own item, with the error that names its faults."""
        folder = self._ycb_folder(spec)
        if folder is not None:
            from pack_sim.assets.ycb import YCBFormatError, ycb_mesh_paths

            return ycb_mesh_paths(folder)[0], YCBFormatError
        if spec.mesh_path:
            from pack_sim.assets.mesh_items import CatalogueFileError

            return Path(spec.mesh_path), CatalogueFileError
        return None

    def _ycb_folder(self, spec: ItemSpec) -> Path | None:
        if self.ycb_root is None or not spec.ycb_id:
            return None
        folder = self.ycb_root / spec.ycb_id
        return folder if folder.exists() else None

    def _cache_key(self, name: str) -> str:
        spec = get_item(name, self.catalogue)
        folder = self._ycb_folder(spec)
        if folder is not None:
            source = f"ycb:{folder.resolve()}:{_files_digest(folder)}"
        elif spec.mesh_path:
            source = f"mesh:{spec.mesh_path}:{_files_digest(Path(spec.mesh_path).parent, recursive=False)}"
        else:
            source = _generator_version()
        return hashlib.sha256(f"{spec!r}|{source}".encode()).hexdigest()[:16]

    def asset_folder(self, name: str) -> Path:
        """Where the item's asset files are cached (one folder per item and source; see ``asset``)."""
        return self.asset_dir / f"{name}-{self._cache_key(name)}"

    def visual_file(self, name: str) -> Path | None:
        """The item's visual mesh (OBJ, in its actor frame: bottom centre at the origin, metres) if
        its asset is on disk already (``asset`` wrote it: the simulator's or a twin's), else None.
        Writes nothing, so a viewer can ask without preparing a mesh."""
        if name in self._assets:
            return self._assets[name].visual_path
        folder = self.asset_folder(name)
        return folder / "visual.obj" if (folder / "done").exists() else None

    def asset(self, name: str) -> ItemAsset:
        if name in self._assets:
            return self._assets[name]
        folder = self.asset_folder(name)
        if not (folder / "done").exists():
            self._write_asset(name, folder)
        mesh = self.mesh(name)
        parts = tuple(sorted(folder.glob("collision_*.obj")))
        volume = float(sum(trimesh.convex.convex_hull(p).volume for p in mesh.collision_parts))
        asset = ItemAsset(name, folder / "visual.obj", parts, tuple(float(e) for e in mesh.extents), volume)
        self._assets[name] = asset
        return asset

    def _write_asset(self, name: str, folder: Path) -> None:
        mesh = self.mesh(name)
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=folder.parent))
        try:
            mesh.visual.export(tmp / "visual.obj")
            for k, part in enumerate(mesh.collision_parts):
                trimesh.convex.convex_hull(np.asarray(part)).export(tmp / f"collision_{k:02d}.obj")
            (tmp / "done").write_text(name)
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(tmp, 0o777 & ~mask)  # mkdtemp makes folders private; a cache may be shared
            try:
                os.rename(tmp, folder)
            except OSError:  # another worker finished first: theirs is identical
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
