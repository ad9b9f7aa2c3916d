"""Procedural meshes for the catalogue items: textured visual meshes plus convex collision parts.

The real YCB scans cannot be shipped, so each item is generated from its catalogue entry: boxes with
printed panels, cans and bottles as surfaces of revolution with a label wrap, fruit as deformed
spheres with skins, and a curved banana swept along an arc. Every mesh has its origin at the bottom
centre of its bounding box and its resting orientation in the box frame's axes. Non-convex shapes
(banana, bottle) come with a convex decomposition rather than one hull, so items can nest.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import trimesh
from PIL import Image

from pack_sim.assets import textures
from pack_sim.assets.catalogue import ItemSpec
from pack_sim.assets.variants import texture_style


@dataclass
class ItemMesh:
    """A textured visual mesh and its convex collision parts (vertex arrays), bottom centre at origin."""

    name: str
    visual: trimesh.Trimesh
    collision_parts: list[np.ndarray]

    @property
    def extents(self) -> np.ndarray:
        return self.visual.bounds[1] - self.visual.bounds[0]


def item_rng(name: str) -> np.random.Generator:
    """A generator seeded from the item name, so an item looks the same on every machine and run."""
    return np.random.default_rng(int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little"))


def grid_mesh(
    points: np.ndarray, uv_rect: tuple[float, float, float, float] = (0, 0, 1, 1)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate a (rows, cols, 3) grid of points; uv spans uv_rect = (u0, v0, u1, v1).

    Rows run along v (bottom to top), columns along u; a closed seam repeats its first column.
    """
    rows, cols = points.shape[:2]
    u0, v0, u1, v1 = uv_rect
    uu, vv = np.meshgrid(np.linspace(u0, u1, cols), np.linspace(v0, v1, rows))
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return points.reshape(-1, 3), faces, np.stack([uu.ravel(), vv.ravel()], 1)


def textured(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, image: np.ndarray) -> trimesh.Trimesh:
    material = trimesh.visual.material.SimpleMaterial(
        image=Image.fromarray(image), diffuse=[255, 255, 255, 255]
    )
    visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, visual=visual, process=False)
    if mesh.volume < 0:  # keep normals pointing outward whatever the parametrisation's handedness
        mesh.faces = mesh.faces[:, ::-1]
    return mesh


def revolution_grid(
    profile_r: np.ndarray, profile_z: np.ndarray, scale_xy: tuple[float, float], segments: int = 48
) -> np.ndarray:
    """Points of a surface of revolution (elliptic cross-sections) as a (rows, segments + 1, 3) grid."""
    theta = np.linspace(0, 2 * np.pi, segments + 1)
    theta[-1] = 0.0  # exact seam
    x = profile_r[:, None] * np.cos(theta)[None] * scale_xy[0]
    y = profile_r[:, None] * np.sin(theta)[None] * scale_xy[1]
    z = np.broadcast_to(profile_z[:, None], x.shape)
    return np.stack([x, y, z], -1)


def smooth_profile(knots: list[tuple[float, float]], rows: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Resample (z, r) knots, both in [0, 1], to `rows` points evenly spaced along the profile's length."""
    k = np.asarray(knots, float)
    fine = np.linspace(0, 1, 400)
    z = np.interp(fine, np.linspace(0, 1, len(k)), k[:, 0])
    r = np.interp(fine, np.linspace(0, 1, len(k)), k[:, 1])
    # Light smoothing keeps the interpolated profile free of kinks while pinning both poles.
    kernel = np.ones(15) / 15
    r = np.convolve(np.pad(r, 7, mode="edge"), kernel, mode="valid")
    r[0] = k[0, 1]
    r[-1] = k[-1, 1]
    arc = np.concatenate([[0], np.cumsum(np.hypot(np.diff(z), np.diff(r)))])
    s = np.linspace(0, arc[-1], rows)
    return np.interp(s, arc, r), np.interp(s, arc, z)


def convex_bands(grid: np.ndarray, splits: list[float]) -> list[np.ndarray]:
    """Split a grid's rows at fractions `splits` of its height: one convex hull point set per band."""
    rows = grid.shape[0]
    cuts = [0] + [int(round(s * (rows - 1))) for s in splits] + [rows - 1]
    return [grid[lo : hi + 1].reshape(-1, 3) for lo, hi in zip(cuts[:-1], cuts[1:])]


def box_mesh(spec: ItemSpec) -> ItemMesh:
    """A cuboid whose six faces each map to one panel of a 3 x 2 texture atlas."""
    sx, sy, sz = spec.size
    hx, hy = sx / 2, sy / 2
    corners = {  # each face: four corners counter-clockwise seen from outside
        "top": [(-hx, -hy, sz), (hx, -hy, sz), (hx, hy, sz), (-hx, hy, sz)],
        "bottom": [(-hx, hy, 0), (hx, hy, 0), (hx, -hy, 0), (-hx, -hy, 0)],
        "front": [(-hx, -hy, 0), (hx, -hy, 0), (hx, -hy, sz), (-hx, -hy, sz)],
        "back": [(hx, hy, 0), (-hx, hy, 0), (-hx, hy, sz), (hx, hy, sz)],
        "left": [(-hx, hy, 0), (-hx, -hy, 0), (-hx, -hy, sz), (-hx, hy, sz)],
        "right": [(hx, -hy, 0), (hx, hy, 0), (hx, hy, sz), (hx, -hy, sz)],
    }
    verts, faces, uvs = [], [], []
    for k, quad in enumerate(corners.values()):
        col, row = k % 3, k // 3
        u0, u1 = col / 3, (col + 1) / 3
        v1, v0 = 1 - row / 2, 1 - (row + 1) / 2
        base = len(verts)
        verts += quad
        uvs += [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]
        faces += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    image = textures.box_atlas(spec.colors, item_rng(spec.name))
    mesh = textured(np.array(verts), np.array(faces), np.array(uvs), image)
    return ItemMesh(spec.name, mesh, [np.array(verts)])


def revolution_mesh(
    spec: ItemSpec, knots: list[tuple[float, float]], image: np.ndarray, splits: list[float] | None = None
) -> ItemMesh:
    """A surface of revolution sized to the item's extents; `splits` cuts it into convex bands."""
    r, z = smooth_profile(knots)
    z = (z - z.min()) / (z.max() - z.min())  # a dimple may have moved the top pole
    grid = revolution_grid(r, z * spec.size[2], (spec.size[0] / 2, spec.size[1] / 2))
    v, f, uv = grid_mesh(grid)
    parts = convex_bands(grid, splits) if splits else [grid.reshape(-1, 3)]
    return ItemMesh(spec.name, textured(v, f, uv, image), parts)


def sphere_knots(dimple: float, flat: float = 0.35) -> list[tuple[float, float]]:
    """Profile of a fruit: a sphere, slightly flattened at the base and dimpled at the stem."""
    phi = np.linspace(0, np.pi, 25)
    r = np.sin(phi)
    z = (1 - np.cos(phi)) / 2
    r[1] = max(r[1], flat)  # flattened base so the fruit rests instead of rolling
    z[-1] -= dimple  # stem dimple
    z[-2] -= dimple * 0.3
    return list(zip(z, r))


def fruit_mesh(spec: ItemSpec) -> ItemMesh:
    rng = item_rng(spec.name)
    if spec.shape == "sphere":
        knots = sphere_knots(spec.extra.get("dimple", 0.05))
        image = textures.fruit_skin(spec.colors, rng, top_color=(90, 70, 30), top_from=0.97)
        return revolution_mesh(spec, knots, image)
    if spec.shape == "pear":
        knots = [
            (0, 0),
            (0.01, 0.45),
            (0.06, 0.85),
            (0.2, 1.0),
            (0.38, 0.93),
            (0.55, 0.68),
            (0.72, 0.5),
            (0.88, 0.4),
            (0.97, 0.22),
            (1.0, 0),
        ]
        image = textures.fruit_skin(spec.colors, rng, top_color=(90, 70, 30), top_from=0.97)
        return revolution_mesh(spec, knots, image, splits=[0.45])  # bulb and neck: the waist is concave
    if spec.shape == "strawberry":
        # Broad calyx end down (its stable resting side), tip up.
        knots = [
            (0, 0),
            (0.02, 0.6),
            (0.08, 0.9),
            (0.25, 1.0),
            (0.5, 0.85),
            (0.75, 0.55),
            (0.93, 0.2),
            (1.0, 0),
        ]
        image = textures.fruit_skin(spec.colors, rng, seeds=True, bottom_color=spec.colors[1], bottom_to=0.1)
        return revolution_mesh(spec, knots, image)
    if spec.shape == "ellipsoid":
        return lemon_mesh(spec, rng)
    raise ValueError(f"{spec.name}: no fruit generator for shape {spec.shape!r}")


LYING_FLAT = 0.04
"""Share of a lying fruit's height cut off underneath: the flat patch it rests on. Without it the
lemon and kiwi rolled about their long axis onto the nearest facet of their hull (7 degrees for
the catalogue lemon, up to 38 for a kiwi variant taller than wide), so half of the lemon variants
were unstable anywhere on an empty floor. The patch reaches 0.39 of the radius to either side
of the bottom line, like the spheres' flattened base (0.35)."""


def lemon_mesh(spec: ItemSpec, rng: np.random.Generator) -> ItemMesh:
    """A lemon lying on its side: an ellipsoid with pointed tips, long axis along x, resting on a
    small flat patch (LYING_FLAT)."""
    phi = np.linspace(0, np.pi, 25)
    knots = list(zip((1 - np.cos(phi)) / 2, np.sin(phi) ** 0.8))
    r, z = smooth_profile(knots)
    length, width, height = spec.size
    grid = revolution_grid(r, z * length, (height / 2, width / 2))
    # Rotate the revolution axis (z) onto x (a proper rotation), then rest the lemon on the floor.
    pts = grid[..., [2, 1, 0]] * np.array([1, 1, -1])
    pts = pts - np.array([length / 2, 0, pts[..., 2].min()])
    pts[..., 2] = np.maximum(pts[..., 2], LYING_FLAT * height) - LYING_FLAT * height
    v, f, uv = grid_mesh(pts)
    mesh = textured(v, f, uv, textures.fruit_skin(spec.colors, rng))
    return ItemMesh(spec.name, mesh, [pts.reshape(-1, 3)])


def banana_mesh(spec: ItemSpec, segments: int = 6) -> ItemMesh:
    """A banana lying on its side: a tapered tube swept along a circular arc in the floor plane."""
    length, width, height = spec.size
    radius = spec.extra.get("radius", height / 2)
    sagitta = width - 2 * radius  # how far the arc bows out
    chord = length - 2 * radius * 0.4
    arc_r = (chord**2 / 4 + sagitta**2) / (2 * sagitta)
    half_angle = np.arcsin(chord / 2 / arc_r)
    rows, cols = 48, 24
    t = np.linspace(-half_angle, half_angle, rows)
    centre = np.stack(
        [arc_r * np.sin(t), arc_r * np.cos(t) - arc_r * np.cos(half_angle), np.full(rows, radius)], 1
    )
    tangent = np.stack([np.cos(t), -np.sin(t), np.zeros(rows)], 1)
    normal = np.stack([np.sin(t), np.cos(t), np.zeros(rows)], 1)  # in-plane, outward from the arc
    up = np.array([0, 0, 1.0])
    s = np.linspace(-1, 1, rows)
    taper = np.clip(1 - np.abs(s) ** 6, 0.05, 1) ** 0.5
    theta = np.linspace(0, 2 * np.pi, cols + 1)
    theta[-1] = 0.0
    ring = np.cos(theta)[None, :, None] * normal[:, None] + np.sin(theta)[None, :, None] * up
    pts = centre[:, None] + radius * taper[:, None, None] * ring
    # Close the tips: collapse the end rings onto the centreline, nudged outward along the tangent.
    pts[0] = centre[0] - tangent[0] * radius * 0.3
    pts[-1] = centre[-1] + tangent[-1] * radius * 0.3
    pts[..., :2] -= (pts[..., :2].reshape(-1, 2).max(0) + pts[..., :2].reshape(-1, 2).min(0)) / 2
    pts[..., 2] -= pts[..., 2].min()
    v, f, uv = grid_mesh(pts)
    image = textures.fruit_skin(
        spec.colors[:1] + spec.colors[:1],
        item_rng(spec.name),
        top_color=spec.colors[1],
        top_from=0.96,
        bottom_color=spec.colors[1],
        bottom_to=0.04,
    )
    mesh = textured(v, f, uv, image)
    bands = np.array_split(np.arange(rows), segments)
    parts = [pts[max(b[0] - 1, 0) : b[-1] + 1].reshape(-1, 3) for b in bands]
    return ItemMesh(spec.name, mesh, parts)


def fit_to_size(mesh: ItemMesh, size: tuple[float, float, float]) -> ItemMesh:
    """Scale a generated mesh and its collision parts to the catalogue extents, bottom centre at 0."""
    lo, hi = mesh.visual.bounds
    scale = np.asarray(size) / (hi - lo)
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    mesh.visual.vertices = (mesh.visual.vertices + shift) * scale
    mesh.collision_parts = [(p + shift) * scale for p in mesh.collision_parts]
    return mesh


def generate_item_mesh(spec: ItemSpec) -> ItemMesh:
    """Generate the item's mesh from its catalogue entry, fitted to its size, bottom centre at the
    origin; a variant (pack_sim.assets.variants) is repainted in its own texture style."""
    mesh = fit_to_size(_generate_shape(spec), spec.size)
    style = texture_style(spec)
    if style is not None:
        material = mesh.visual.visual.material
        h, w = np.asarray(material.image).shape[:2]
        rng = item_rng(spec.name)
        if spec.shape == "box":  # one panel per face of the 3 x 2 atlas
            tile_h, tile_w = h // 2, w // 3
            rows = [
                np.concatenate([textures.paint(style, spec.colors, rng, tile_h, tile_w) for _ in range(3)], 1)
                for _ in range(2)
            ]
            image = np.concatenate(rows, 0)
        else:
            image = textures.paint(style, spec.colors, rng, h, w)
        material.image = Image.fromarray(image)
    return mesh


def bag_mesh(spec: ItemSpec, rows: int = 24, cols: int = 32) -> ItemMesh:
    """A filled bag (bread, chips) lying flat: a squashed superellipsoid, pillow-like, with a flat
    patch underneath where it rests. Convex, so its hull is its collision shape."""
    eps_v, eps_h = 0.6, 0.35  # exponents: rounded top and bottom, nearly square in plan view
    theta = np.linspace(-np.pi / 2, np.pi / 2, rows)
    phi = np.linspace(-np.pi, np.pi, cols + 1)
    phi[-1] = -np.pi

    def power(v: np.ndarray, e: float) -> np.ndarray:
        return np.sign(v) * np.abs(v) ** e

    ct, st = power(np.cos(theta), eps_v)[:, None], power(np.sin(theta), eps_v)[:, None]
    cp, sp = power(np.cos(phi), eps_h)[None], power(np.sin(phi), eps_h)[None]
    pts = np.stack([ct * cp, ct * sp, np.broadcast_to(st, (rows, cols + 1))], -1)
    pts[..., 2] = np.maximum(pts[..., 2], -0.8)  # the flat patch it rests on
    pts = pts * 0.5 + np.array([0.0, 0.0, 0.5])
    v, f, uv = grid_mesh(pts)
    image = textures.label_wrap(spec.colors, item_rng(spec.name), label_range=(0.3, 0.7), cap_from=1.0)
    return ItemMesh(spec.name, textured(v, f, uv, image), [pts.reshape(-1, 3)])


def _generate_shape(spec: ItemSpec) -> ItemMesh:
    rng = item_rng(spec.name)
    if spec.shape == "box":
        return box_mesh(spec)
    if spec.shape == "cylinder":
        knots = [(0, 0), (0, 0.95), (0.01, 1.0), (0.99, 1.0), (1.0, 0.95), (1.0, 0)]
        return revolution_mesh(spec, knots, textures.label_wrap(spec.colors, rng, label_range=(0.15, 0.85)))
    if spec.shape == "bottle":
        neck = spec.extra.get("neck_ratio", 0.35)
        shoulder = spec.extra.get("shoulder", 0.72)
        knots = [
            (0, 0),
            (0, 0.95),
            (0.02, 1.0),
            (shoulder, 1.0),
            (shoulder + 0.1, 0.6),
            (0.88, neck),
            (0.97, neck),
            (1.0, neck * 0.9),
            (1.0, 0),
        ]
        image = textures.label_wrap(spec.colors, rng, label_range=(0.15, shoulder - 0.05), cap_from=0.88)
        return revolution_mesh(spec, knots, image, splits=[shoulder])
    if spec.shape == "banana":
        return banana_mesh(spec)
    if spec.shape == "bag":
        return bag_mesh(spec)
    return fruit_mesh(spec)
