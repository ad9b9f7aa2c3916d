"""Item variants: the same family at another size and in a look drawn independently of its class.

With one fixed texture per item, colour is a perfect proxy for hard/soft in the training data and
a network learns the proxy (a solid-coloured can went next to the fruit). A variant ``apple~7`` is
the apple family scaled within a plausible range around the catalogue size, with colours and a
texture style (solid, stripes, label-like patches, print, speckles) drawn from one distribution
for fruit, cans and boxes alike, so only geometry carries the class. Deterministic from the family
name and the variant number; the same name gives the same item on every machine.

Variants are split by a seeded hash into the ones training sees and the held-out ones; held-out
variants may also wear a style (checks) that no training variant wears.
"""

from __future__ import annotations

import colorsys
import hashlib
from dataclasses import replace

import numpy as np

from pack_sim.assets.item_spec import RGB, VARIANT_SEPARATOR, ItemSpec

VARIANTS_PER_FAMILY = 32
"""Variant numbers 0..31 exist for every generated family (assets are cached per variant)."""

VARIANT_SPLIT_SEED = 5
HELD_OUT_SHARE = 0.25

TRAINING_STYLES = ("solid", "stripes", "patches", "printed", "speckled")
HELD_OUT_STYLES = ("checks",)
"""A texture style that only held-out variants wear."""

SIZE_RANGE = (0.85, 1.15)
"""Overall scale of a variant against the catalogue size (each axis varies a little more)."""

ROUND = ("sphere", "ellipsoid", "pear", "strawberry")


def variant_name(family: str, k: int) -> str:
    return f"{family}{VARIANT_SEPARATOR}{k}"


def is_held_out_variant(k: int) -> bool:
    """The seed split: about HELD_OUT_SHARE of the variant numbers are never in training data."""
    return bool(np.random.default_rng([VARIANT_SPLIT_SEED, int(k)]).random() < HELD_OUT_SHARE)


TRAINING_VARIANTS: tuple[int, ...] = tuple(
    k for k in range(VARIANTS_PER_FAMILY) if not is_held_out_variant(k)
)
HELD_OUT_VARIANTS: tuple[int, ...] = tuple(k for k in range(VARIANTS_PER_FAMILY) if is_held_out_variant(k))


def _variant_rng(family: str, k: int) -> np.random.Generator:
    digest = hashlib.sha256(f"variant:{family}:{k}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def random_colours(rng: np.random.Generator, n: int = 3) -> tuple[RGB, ...]:
    """``n`` colours with hue, saturation and brightness drawn uniformly: the same for every class."""
    out = []
    for _ in range(n):
        r, g, b = colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.0, 1.0), rng.uniform(0.25, 1.0))
        out.append((int(r * 255), int(g * 255), int(b * 255)))
    return tuple(out)


def variant_spec(base: ItemSpec, k: int) -> ItemSpec:
    """Variant ``k`` of a family: scaled size (round fruit stays round), mass with the volume, and
    colours and texture style independent of the class."""
    if base.mesh_path or base.shape == "mesh":
        raise ValueError(f"{base.name}: variants exist for generated items only, not for meshes")
    if not 0 <= k < VARIANTS_PER_FAMILY:
        raise ValueError(f"variant {k} of {base.name}: variants are numbered 0..{VARIANTS_PER_FAMILY - 1}")
    rng = _variant_rng(base.name, k)
    overall = rng.uniform(*SIZE_RANGE)
    axes = overall * rng.uniform(0.95, 1.05, 3)
    if base.shape == "ellipsoid":
        axes[2] = axes[1]  # lying on its side: the cross-section stays round (taller than wide rolls)
    elif base.shape in ROUND or base.shape in ("cylinder", "bottle"):
        axes[1] = axes[0]  # round in plan view stays round
    size = tuple(float(v * a) for v, a in zip(base.size, axes))
    held_out = is_held_out_variant(k)
    styles = TRAINING_STYLES + (HELD_OUT_STYLES if held_out else ())
    style = int(rng.integers(len(styles)))
    extra = dict(base.extra)
    extra["texture_style"] = float((TRAINING_STYLES + HELD_OUT_STYLES).index(styles[style]))
    return replace(
        base,
        name=variant_name(base.name, k),
        size=size,
        mass=float(base.mass * np.prod(axes)),
        colors=random_colours(rng),
        novel=base.novel or held_out,
        ycb_id="",  # a variant is generated, never the family's YCB scan
        extra=extra,
    )


def texture_style(spec: ItemSpec) -> str | None:
    """The variant's texture style, or None for an item's own catalogue look."""
    if "texture_style" not in spec.extra:
        return None
    return (TRAINING_STYLES + HELD_OUT_STYLES)[int(spec.extra["texture_style"])]


def recoloured_name(family: str, hex_colour: str) -> str:
    """``chips_can~solid_ff0000``: the family at its catalogue size in one solid colour."""
    return f"{family}{VARIANT_SEPARATOR}solid_{hex_colour}"


def recoloured(base: ItemSpec, hex_colour: str) -> ItemSpec:
    """A family in one solid colour (``rrggbb``) at its catalogue size: the recoloured evaluation set."""
    try:
        if len(hex_colour) != 6:
            raise ValueError
        colour = tuple(int(hex_colour[i : i + 2], 16) for i in (0, 2, 4))
    except ValueError:
        raise ValueError(
            f"{base.name}: a solid colour is six hex digits (rrggbb), got {hex_colour!r}"
        ) from None
    extra = dict(base.extra)
    extra["texture_style"] = float(TRAINING_STYLES.index("solid"))
    return replace(
        base, name=recoloured_name(base.name, hex_colour), colors=(colour,) * 3, ycb_id="", extra=extra
    )
