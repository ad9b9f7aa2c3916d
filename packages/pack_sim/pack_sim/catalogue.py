"""The grocery item catalogue: thesis table 2.1 items with YCB sizes and masses, plus held-out novel items.

Every item carries the two labels the semantic rules use (hard/soft, stackable/nonstackable), its
physical size in its canonical resting orientation (the pose a packer puts it down in: boxes lie on
their largest face, cans and bottles stand upright, fruit rests on its side), its mass, and the
parameters the procedural mesh generator needs (shape kind and colours). Sizes are in metres, x/y
the footprint, z the height, all in the box frame's axes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

ShapeKind = Literal["box", "cylinder", "bottle", "sphere", "ellipsoid", "pear", "strawberry", "banana"]
RGB = tuple[int, int, int]


class UnknownItemError(KeyError):
    """Raised for an item name that is not in the catalogue; the message lists the known names."""

    def __str__(self) -> str:  # KeyError would otherwise print the repr with quotes
        return str(self.args[0])


@dataclass(frozen=True)
class ItemSpec:
    """One catalogue entry: labels, physical size and mass, and how to draw it."""

    name: str
    hard: bool
    stackable: bool
    size: tuple[float, float, float]  # x, y, z extents of the resting pose (m)
    mass: float  # kg
    shape: ShapeKind
    colors: tuple[RGB, ...]  # base colour first, then print / accent colours
    novel: bool = False  # held out of training data
    ycb_id: str = ""  # YCB folder name (e.g. "003_cracker_box") for the real-model loader
    friction: float = 0.6
    extra: dict[str, float] = field(default_factory=dict)  # shape-specific parameters

    @property
    def label(self) -> str:
        """Human-readable labels, e.g. 'hard stackable'."""
        return f"{'hard' if self.hard else 'soft'} {'stackable' if self.stackable else 'nonstackable'}"

    @property
    def height(self) -> float:
        return self.size[2]

    @property
    def footprint_radius(self) -> float:
        """Half the footprint diagonal: the largest horizontal reach from the item's centre."""
        return 0.5 * (self.size[0] ** 2 + self.size[1] ** 2) ** 0.5


def _mm(*v: float) -> tuple[float, ...]:
    return tuple(x / 1000.0 for x in v)


_ITEMS: tuple[ItemSpec, ...] = (
    # Hard stackable boxes (YCB food set), lying on their largest face.
    ItemSpec(
        "cracker_box",
        True,
        True,
        _mm(158, 210, 60),
        0.411,
        "box",
        ((200, 30, 35), (250, 205, 40), (255, 255, 255)),
        ycb_id="003_cracker_box",
    ),
    ItemSpec(
        "sugar_box",
        True,
        True,
        _mm(89, 175, 38),
        0.514,
        "box",
        ((245, 240, 225), (235, 190, 30), (40, 80, 160)),
        ycb_id="004_sugar_box",
    ),
    # Hard nonstackable: upright can and bottle.
    ItemSpec(
        "chips_can",
        True,
        False,
        _mm(75, 75, 250),
        0.205,
        "cylinder",
        ((190, 25, 30), (250, 245, 235), (240, 190, 60)),
        ycb_id="001_chips_can",
    ),
    ItemSpec(
        "bleach_cleanser",
        True,
        False,
        _mm(98, 65, 250),
        1.131,
        "bottle",
        ((240, 240, 245), (30, 90, 190), (230, 80, 40)),
        ycb_id="021_bleach_cleanser",
        extra={"neck_ratio": 0.35, "shoulder": 0.72},
    ),
    # Soft stackable boxes.
    ItemSpec(
        "pudding_box",
        False,
        True,
        _mm(110, 89, 35),
        0.187,
        "box",
        ((110, 65, 40), (40, 110, 200), (250, 250, 250)),
        ycb_id="008_pudding_box",
    ),
    ItemSpec(
        "gelatin_box",
        False,
        True,
        _mm(85, 73, 28),
        0.097,
        "box",
        ((220, 60, 90), (250, 250, 250), (40, 110, 200)),
        ycb_id="009_gelatin_box",
    ),
    # Soft nonstackable fruit.
    ItemSpec(
        "banana",
        False,
        False,
        _mm(190, 60, 36),
        0.066,
        "banana",
        ((235, 205, 50), (120, 90, 30)),
        ycb_id="011_banana",
        extra={"radius": 0.018},
    ),
    ItemSpec(
        "apple",
        False,
        False,
        _mm(75, 75, 72),
        0.068,
        "sphere",
        ((200, 30, 35), (240, 200, 60)),
        ycb_id="013_apple",
        extra={"dimple": 0.12},
    ),
    ItemSpec(
        "orange",
        False,
        False,
        _mm(73, 73, 71),
        0.047,
        "sphere",
        ((245, 140, 20), (250, 175, 60)),
        ycb_id="017_orange",
        extra={"dimple": 0.02},
    ),
    ItemSpec(
        "lemon",
        False,
        False,
        _mm(68, 54, 54),
        0.029,
        "ellipsoid",
        ((245, 225, 50), (220, 200, 40)),
        ycb_id="014_lemon",
    ),
    ItemSpec(
        "strawberry",
        False,
        False,
        _mm(44, 44, 55),
        0.018,
        "strawberry",
        ((210, 25, 40), (60, 140, 40), (250, 230, 120)),
        ycb_id="012_strawberry",
    ),
    ItemSpec(
        "peach",
        False,
        False,
        _mm(59, 59, 57),
        0.033,
        "sphere",
        ((245, 160, 90), (220, 70, 60)),
        ycb_id="015_peach",
        extra={"dimple": 0.05},
    ),
    ItemSpec(
        "pear",
        False,
        False,
        _mm(66, 66, 100),
        0.049,
        "pear",
        ((185, 200, 60), (150, 120, 40)),
        ycb_id="016_pear",
    ),
    ItemSpec(
        "plum",
        False,
        False,
        _mm(52, 52, 50),
        0.025,
        "sphere",
        ((110, 30, 80), (70, 20, 60)),
        ycb_id="018_plum",
        extra={"dimple": 0.04},
    ),
    # Novel items, never in training data: one soft, one hard (thesis 3.4: chocolate pie, cleanser).
    ItemSpec(
        "choco_pie_box",
        False,
        True,
        _mm(160, 120, 45),
        0.230,
        "box",
        ((200, 20, 40), (90, 50, 30), (250, 240, 220)),
        novel=True,
    ),
    ItemSpec(
        "cleanser_bottle",
        True,
        False,
        _mm(80, 80, 210),
        0.650,
        "bottle",
        ((60, 150, 220), (250, 250, 250), (20, 60, 140)),
        novel=True,
        extra={"neck_ratio": 0.3, "shoulder": 0.78},
    ),
)

CATALOGUE: dict[str, ItemSpec] = {item.name: item for item in _ITEMS}
TRAINING_ITEMS: tuple[str, ...] = tuple(i.name for i in _ITEMS if not i.novel)
NOVEL_ITEMS: tuple[str, ...] = tuple(i.name for i in _ITEMS if i.novel)


def get_item(name: str, catalogue: dict[str, ItemSpec] | None = None) -> ItemSpec:
    """Look an item up by name, with an error that lists what exists instead of a bare KeyError."""
    cat = CATALOGUE if catalogue is None else catalogue
    try:
        return cat[name]
    except KeyError:
        raise UnknownItemError(f"unknown item {name!r}; known items: {', '.join(sorted(cat))}") from None
