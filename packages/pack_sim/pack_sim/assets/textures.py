"""Procedural texture maps for the generated item meshes.

SAPIEN's renderer ignores per-vertex colours but renders UV-mapped textures, so every generated item
gets a painted image: packaging gets printed-looking panels (bands, a logo, lines of "text"), fruit
gets a base colour with speckles and blush. Deterministic from the given generator.
"""

from __future__ import annotations

import numpy as np

RGB = tuple[int, int, int]


def _jitter(color: RGB, rng: np.random.Generator, amount: float) -> np.ndarray:
    return np.clip(np.asarray(color, float) + rng.normal(0, amount, 3), 0, 255)


def printed_panel(height: int, width: int, colors: tuple[RGB, ...], rng: np.random.Generator) -> np.ndarray:
    """A packaging panel: base colour, an accent band, a logo ellipse and rows of text-like marks."""
    base = np.asarray(colors[0], float)
    accent = np.asarray(colors[1 % len(colors)], float)
    ink = np.asarray(colors[2 % len(colors)], float)
    img = np.empty((height, width, 3), float)
    img[:] = base
    yy, xx = np.mgrid[0:height, 0:width] / np.array([height, width])[:, None, None]
    # Accent band across the panel.
    b0 = rng.uniform(0.1, 0.55)
    img[(yy > b0) & (yy < b0 + rng.uniform(0.15, 0.3))] = accent
    # Logo: an ellipse in the ink colour.
    cx, cy = rng.uniform(0.3, 0.7), rng.uniform(0.2, 0.8)
    rx, ry = rng.uniform(0.12, 0.25), rng.uniform(0.08, 0.16)
    img[((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 < 1] = ink
    # Rows of small dark rectangles read as printed text from the camera's distance.
    dark = np.minimum(base, 60)
    for _ in range(rng.integers(2, 5)):
        y0 = rng.uniform(0.05, 0.9)
        x = rng.uniform(0.05, 0.2)
        while x < rng.uniform(0.6, 0.95):
            w = rng.uniform(0.02, 0.07)
            img[(yy > y0) & (yy < y0 + 0.03) & (xx > x) & (xx < x + w)] = dark
            x += w + 0.015
    img += rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def box_atlas(colors: tuple[RGB, ...], rng: np.random.Generator, tile: int = 128) -> np.ndarray:
    """A 3 x 2 atlas of panels, one per box face (see procedural_meshes.box_mesh for the layout)."""
    rows = []
    for _r in range(2):
        rows.append(np.concatenate([printed_panel(tile, tile, colors, rng) for _ in range(3)], axis=1))
    return np.concatenate(rows, axis=0)


def label_wrap(
    colors: tuple[RGB, ...],
    rng: np.random.Generator,
    size: int = 256,
    label_range: tuple[float, float] = (0.25, 0.75),
    cap_from: float = 0.95,
) -> np.ndarray:
    """A wrap-around texture for cans and bottles: body colour, a printed label band, a cap colour.

    v (image rows, bottom row = bottom of the item) runs along the profile, u around the axis.
    """
    base = np.asarray(colors[0], float)
    img = np.empty((size, size, 3), float)
    img[:] = base
    lo, hi = int(label_range[0] * size), int(label_range[1] * size)
    if hi > lo:
        img[size - hi : size - lo] = printed_panel(hi - lo, size, colors[1:] + colors[:1], rng)
    cap = int(cap_from * size)
    img[: size - cap] = np.asarray(colors[-1], float)
    img += rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def fruit_skin(
    colors: tuple[RGB, ...],
    rng: np.random.Generator,
    size: int = 256,
    seeds: bool = False,
    top_color: RGB | None = None,
    top_from: float = 0.93,
    bottom_color: RGB | None = None,
    bottom_to: float = 0.0,
) -> np.ndarray:
    """A fruit skin: base colour, soft blush patches of the second colour, speckles, optional seeds."""
    base = _jitter(colors[0], rng, 4)
    blush = np.asarray(colors[1 % len(colors)], float)
    yy, xx = np.mgrid[0:size, 0:size] / size
    img = np.empty((size, size, 3), float)
    img[:] = base
    weight = np.zeros((size, size))
    for _ in range(rng.integers(2, 5)):
        cx, cy, r = rng.uniform(0, 1), rng.uniform(0.2, 0.8), rng.uniform(0.1, 0.3)
        dx = np.minimum(np.abs(xx - cx), 1 - np.abs(xx - cx))  # wraps around u
        weight = np.maximum(weight, np.exp(-(dx**2 + (yy - cy) ** 2) / r**2))
    img = img * (1 - 0.6 * weight[..., None]) + blush * 0.6 * weight[..., None]
    img += rng.normal(0, 6, img.shape)
    if seeds:
        n = 300
        sy, sx = rng.integers(0, size, n), rng.integers(0, size, n)
        seed_col = np.asarray(colors[2 % len(colors)], float)
        for dy in (0, 1):
            for dx in (0, 1):
                img[(sy + dy) % size, (sx + dx) % size] = seed_col
    # Image row 0 is the top of the item (v = 1).
    if top_color is not None:
        img[: int((1 - top_from) * size) + 1] = np.asarray(top_color, float)
    if bottom_color is not None and bottom_to > 0:
        img[size - int(bottom_to * size) - 1 :] = np.asarray(bottom_color, float)
    return np.clip(img, 0, 255).astype(np.uint8)


def paint(
    style: str, colors: tuple[RGB, ...], rng: np.random.Generator, height: int = 256, width: int = 256
) -> np.ndarray:
    """One texture in a variant's style (see pack_sim.assets.variants), the same for every kind of
    item: solid, stripes, patches (label-like rectangles), printed (a packaging panel), speckled
    (a fruit-like skin) or checks."""
    base = np.asarray(colors[0], float)
    others = [np.asarray(c, float) for c in colors[1:]] or [base]
    img = np.empty((height, width, 3), float)
    img[:] = base
    yy, xx = np.mgrid[0:height, 0:width] / np.array([height, width])[:, None, None]
    if style == "solid":
        pass
    elif style == "stripes":
        along = yy if rng.random() < 0.5 else xx
        period = rng.uniform(0.08, 0.35)
        band = np.floor(along / period).astype(int) % (len(others) + 1)
        for i, c in enumerate(others, start=1):
            img[band == i] = c
    elif style == "patches":
        for _ in range(rng.integers(2, 6)):
            x0, y0 = rng.uniform(0, 0.8, 2)
            w, h = rng.uniform(0.1, 0.45, 2)
            img[(xx > x0) & (xx < x0 + w) & (yy > y0) & (yy < y0 + h)] = others[
                int(rng.integers(len(others)))
            ]
    elif style == "printed":
        return printed_panel(height, width, colors, rng)
    elif style == "speckled":
        return fruit_skin(colors, rng, size=max(height, width))[:height, :width]
    elif style == "checks":
        n = int(rng.integers(3, 9))
        img[(np.floor(yy * n) + np.floor(xx * n)) % 2 == 1] = others[0]
    else:
        raise ValueError(f"unknown texture style {style!r}")
    img += rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)
