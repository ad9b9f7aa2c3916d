"""The grocery item catalogue: thesis table 2.1 items with YCB sizes and masses, plus held-out novel items.

Every item carries the two labels the semantic rules use (hard/soft, stackable/nonstackable), its
physical size in its canonical resting orientation (the pose a packer puts it down in: boxes lie on
their largest face, cans and bottles stand upright, fruit rests on its side), its mass, and the
parameters the procedural mesh generator needs (shape kind and colours). Sizes are in metres, x/y
the footprint, z the height, all in the box frame's axes.
"""

from __future__ import annotations

from dataclasses import replace

from pack_sim.assets import variants
from pack_sim.assets.item_spec import (  # noqa: F401 - the catalogue's vocabulary, re-exported
    RGB,
    VARIANT_SEPARATOR,
    ItemSpec,
    ShapeKind,
    UnknownItemError,
    family_of,
    label_text,
)

# Base colour first, then print / accent colours (what the procedural textures are painted with).
COLOURS: dict[str, tuple[RGB, ...]] = {
    "cracker_box": ((200, 30, 35), (250, 205, 40), (255, 255, 255)),
    "sugar_box": ((245, 240, 225), (235, 190, 30), (40, 80, 160)),
    "chips_can": ((190, 25, 30), (250, 245, 235), (240, 190, 60)),
    "bleach_cleanser": ((240, 240, 245), (30, 90, 190), (230, 80, 40)),
    "pudding_box": ((110, 65, 40), (40, 110, 200), (250, 250, 250)),
    "gelatin_box": ((220, 60, 90), (250, 250, 250), (40, 110, 200)),
    "banana": ((235, 205, 50), (120, 90, 30)),
    "apple": ((200, 30, 35), (240, 200, 60)),
    "orange": ((245, 140, 20), (250, 175, 60)),
    "lemon": ((245, 225, 50), (220, 200, 40)),
    "strawberry": ((210, 25, 40), (60, 140, 40), (250, 230, 120)),
    "peach": ((245, 160, 90), (220, 70, 60)),
    "pear": ((185, 200, 60), (150, 120, 40)),
    "plum": ((110, 30, 80), (70, 20, 60)),
    "choco_pie_box": ((200, 20, 40), (90, 50, 30), (250, 240, 220)),
    "cleanser_bottle": ((60, 150, 220), (250, 250, 250), (20, 60, 140)),
    # The families beyond table 2.1 (their look in variety data is drawn per variant, see variants).
    "cereal_box": ((230, 170, 40), (200, 40, 30), (255, 255, 255)),
    "tea_box": ((30, 110, 60), (230, 210, 150), (250, 250, 250)),
    "soup_can": ((200, 30, 30), (250, 250, 250), (210, 190, 120)),
    "tuna_can": ((40, 80, 160), (230, 230, 235), (250, 200, 40)),
    "water_bottle": ((150, 200, 230), (40, 90, 200), (250, 250, 250)),
    "jam_jar": ((140, 20, 50), (240, 230, 200), (200, 160, 60)),
    "sauce_bottle": ((180, 40, 20), (250, 240, 220), (30, 30, 30)),
    "butter_box": ((250, 230, 120), (30, 90, 170), (250, 250, 250)),
    "tofu_box": ((245, 245, 240), (60, 150, 60), (30, 30, 30)),
    "cookie_box": ((120, 70, 40), (250, 200, 80), (250, 250, 250)),
    "tomato": ((220, 40, 30), (240, 90, 40), (60, 120, 40)),
    "kiwi": ((140, 110, 60), (110, 90, 50)),
    "avocado": ((50, 80, 30), (30, 50, 20)),
    "bread_bag": ((230, 200, 150), (250, 250, 250), (200, 60, 40)),
    "chips_bag": ((240, 200, 30), (220, 40, 40), (250, 250, 250)),
}


STANDING_SHAPES: tuple[ShapeKind, ...] = ("cylinder", "bottle")
"""Cans and bottles stand. Their entries say ``mesh_pose="upright"``, so a mesh of one (a YCB scan
under ``--ycb-root``, a catalogue file's ``ycb:`` entry for it) keeps the scan's own up axis up: its
most stable resting pose (``auto``) lays a tall can or bottle on its side (a scanned chips can came
out 75 mm tall). The generated meshes stand at their catalogue size either way."""


def _item(
    name: str, labels: str, size_mm: tuple[float, float, float], grams: float, shape: ShapeKind, **kw
) -> ItemSpec:
    """One catalogue row: labels as in table 2.1 ('hard stackable'), size in mm, mass in g; a can or
    a bottle stands (STANDING_SHAPES)."""
    kw.setdefault("mesh_pose", "upright" if shape in STANDING_SHAPES else "auto")
    hard, stackable = labels.split()
    return ItemSpec(
        name,
        hard == "hard",
        stackable == "stackable",
        tuple(v / 1000.0 for v in size_mm),
        grams / 1000.0,
        shape,
        COLOURS[name],
        **kw,
    )


def labels_from_properties(rigid: bool, flat_top: bool, bears_load: bool) -> str:
    """The table 2.1 labels from an item's physics: hard when rigid (soft: deformable or bruisable),
    stackable when it rests stably on a flat face and carries an item on its flat top."""
    return f"{'hard' if rigid else 'soft'} {'stackable' if flat_top and bears_load else 'nonstackable'}"


def _family(
    name: str,
    rigid: bool,
    flat_top: bool,
    bears_load: bool,
    size_mm: tuple[float, float, float],
    grams: float,
    shape: ShapeKind,
    **kw,
) -> ItemSpec:
    """A family beyond table 2.1: its labels follow from its physical properties."""
    return _item(name, labels_from_properties(rigid, flat_top, bears_load), size_mm, grams, shape, **kw)


# fmt: off
_ITEMS: tuple[ItemSpec, ...] = (
    # Hard stackable boxes (YCB food set), lying on their largest face.
    _item("cracker_box", "hard stackable", (158, 210, 60), 411, "box", ycb_id="003_cracker_box"),
    _item("sugar_box", "hard stackable", (89, 175, 38), 514, "box", ycb_id="004_sugar_box"),
    # Hard nonstackable: an upright can and bottle.
    _item("chips_can", "hard nonstackable", (75, 75, 250), 205, "cylinder", ycb_id="001_chips_can"),
    _item("bleach_cleanser", "hard nonstackable", (98, 65, 250), 1131, "bottle",
          ycb_id="021_bleach_cleanser", extra={"neck_ratio": 0.35, "shoulder": 0.72}),
    # Soft stackable boxes.
    _item("pudding_box", "soft stackable", (110, 89, 35), 187, "box", ycb_id="008_pudding_box"),
    _item("gelatin_box", "soft stackable", (85, 73, 28), 97, "box", ycb_id="009_gelatin_box"),
    # Soft nonstackable fruit, resting on its side.
    _item("banana", "soft nonstackable", (190, 60, 36), 66, "banana", ycb_id="011_banana",
          extra={"radius": 0.018}),
    _item("apple", "soft nonstackable", (75, 75, 72), 68, "sphere", ycb_id="013_apple",
          extra={"dimple": 0.12}),
    _item("orange", "soft nonstackable", (73, 73, 71), 47, "sphere", ycb_id="017_orange",
          extra={"dimple": 0.02}),
    _item("lemon", "soft nonstackable", (68, 54, 54), 29, "ellipsoid", ycb_id="014_lemon"),
    _item("strawberry", "soft nonstackable", (44, 44, 55), 18, "strawberry", ycb_id="012_strawberry"),
    _item("peach", "soft nonstackable", (59, 59, 57), 33, "sphere", ycb_id="015_peach",
          extra={"dimple": 0.05}),
    _item("pear", "soft nonstackable", (66, 66, 100), 49, "pear", ycb_id="016_pear"),
    _item("plum", "soft nonstackable", (52, 52, 50), 25, "sphere", ycb_id="018_plum", extra={"dimple": 0.04}),
    # Novel items, never in training data: one soft, one hard (thesis 3.4: chocolate pie, cleanser).
    _item("choco_pie_box", "soft stackable", (160, 120, 45), 230, "box", novel=True),
    _item("cleanser_bottle", "hard nonstackable", (80, 80, 210), 650, "bottle", novel=True,
          extra={"neck_ratio": 0.3, "shoulder": 0.78}),
)

# Families beyond table 2.1, for data whose classes geometry must carry: boxes, cans, bottles, jars,
# fruit and bags. Rigid / flat top / carries a load, then size (mm) and mass (g).
_MORE_FAMILIES: tuple[ItemSpec, ...] = (
    _family("cereal_box", True, True, True, (190, 270, 65), 500, "box"),
    _family("tea_box", True, True, True, (130, 75, 65), 120, "box"),
    _family("soup_can", True, True, True, (67, 67, 100), 400, "cylinder"),  # a can stands on its lid
    _family("tuna_can", True, True, True, (85, 85, 40), 180, "cylinder"),
    _family("water_bottle", True, False, False, (70, 70, 230), 520, "bottle",
            extra={"neck_ratio": 0.4, "shoulder": 0.75}),
    _family("jam_jar", True, False, False, (75, 75, 105), 450, "bottle",  # glass: a lid, no load
            extra={"neck_ratio": 0.8, "shoulder": 0.72}),
    _family("sauce_bottle", True, False, False, (60, 60, 190), 400, "bottle",
            extra={"neck_ratio": 0.32, "shoulder": 0.62}),
    _family("butter_box", False, True, True, (130, 65, 50), 250, "box"),  # soft: dents, but stacks
    _family("tofu_box", False, True, True, (110, 90, 45), 400, "box"),
    _family("cookie_box", False, True, True, (150, 110, 50), 200, "box"),
    _family("tomato", False, False, False, (65, 65, 55), 90, "sphere", extra={"dimple": 0.06}),
    _family("kiwi", False, False, False, (70, 55, 55), 75, "ellipsoid"),
    _family("avocado", False, False, False, (70, 70, 105), 170, "pear"),
    _family("bread_bag", False, False, False, (130, 220, 100), 400, "bag"),  # deformable: no flat top
    _family("chips_bag", False, False, False, (180, 240, 70), 90, "bag"),
)
# fmt: on

FAMILY_SPLIT_SEED = 12
"""Which of the families above training never sees: one per label group, drawn with this seed."""


def _held_out_families(families: tuple[ItemSpec, ...]) -> frozenset[str]:
    import numpy as np  # only here: the catalogue is otherwise plain data

    rng = np.random.default_rng(FAMILY_SPLIT_SEED)
    out = set()
    for labels in sorted({s.label for s in families}):
        group = sorted(s.name for s in families if s.label == labels)
        out.add(group[int(rng.integers(len(group)))])
    return frozenset(out)


_HELD_OUT = _held_out_families(_MORE_FAMILIES)
_ALL = _ITEMS + tuple(replace(s, novel=s.name in _HELD_OUT) for s in _MORE_FAMILIES)

CATALOGUE: dict[str, ItemSpec] = {item.name: item for item in _ALL}
TRAINING_ITEMS: tuple[str, ...] = tuple(i.name for i in _ITEMS if not i.novel)
"""The fourteen items of thesis table 2.1."""
NOVEL_ITEMS: tuple[str, ...] = tuple(i.name for i in _ITEMS if i.novel)
"""The thesis's novel items (section 3.4)."""
TRAINING_FAMILIES: tuple[str, ...] = TRAINING_ITEMS + tuple(
    s.name for s in _MORE_FAMILIES if s.name not in _HELD_OUT
)
"""What variety data is made of: table 2.1 and the families that are not held out."""
HELD_OUT_FAMILIES: tuple[str, ...] = NOVEL_ITEMS + tuple(
    s.name for s in _MORE_FAMILIES if s.name in _HELD_OUT
)
"""Families no training data contains: the thesis's novel items and one family per label group."""


def get_item(name: str, catalogue: dict[str, ItemSpec] | None = None) -> ItemSpec:
    """Look an item up by name, with an error that lists what exists instead of a bare KeyError."""
    cat = CATALOGUE if catalogue is None else catalogue
    try:
        return cat[name]
    except KeyError:
        pass
    family, sep, k = name.partition(VARIANT_SEPARATOR)
    if sep and family in cat:
        if k.isdigit():
            return variants.variant_spec(cat[family], int(k))
        if k.startswith("solid_"):
            return variants.recoloured(cat[family], k.removeprefix("solid_"))
    raise UnknownItemError(
        f"unknown item {name!r}; known items: {', '.join(sorted(cat))} (and their variants, "
        f"e.g. {next(iter(sorted(cat)))}{VARIANT_SEPARATOR}3)"
    ) from None
