"""The complete 6D item cloud: points sampled on the item surface with their texture colours.

Origin at the item's bottom centre, axes those of the box frame with the item in its canonical
resting orientation (what the model's item-as-kernel translation assumes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from pack_sim.assets.item_library import ItemLibrary
from pack_sim.assets.procedural_meshes import ItemMesh


@dataclass(frozen=True)
class ItemCloud:
    name: str
    xyz: np.ndarray  # (m, 3) float32
    rgb: np.ndarray  # (m, 3) uint8

    def __len__(self) -> int:
        return len(self.xyz)


def sample_item_cloud(mesh: ItemMesh, m: int = 10000, seed: int = 0) -> ItemCloud:
    """Area-uniform surface samples with colours read from the texture (trimesh sample_surface)."""
    if m <= 0:
        raise ValueError(f"item cloud size must be positive, got {m}")
    xyz, _faces, colors = trimesh.sample.sample_surface(mesh.visual, m, sample_color=True, seed=seed)
    return ItemCloud(mesh.name, np.asarray(xyz, np.float32), np.asarray(colors)[:, :3].astype(np.uint8))


def item_cloud(name: str, m: int = 10000, seed: int = 0, library: ItemLibrary | None = None) -> ItemCloud:
    """The complete cloud of a catalogue item by name."""
    return sample_item_cloud((library or ItemLibrary()).mesh(name), m, seed)
