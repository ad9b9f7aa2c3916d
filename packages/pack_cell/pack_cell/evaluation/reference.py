"""The thesis's experiment cases and its own reported figures (chapter 3), for side-by-side tables.

These numbers are quoted from the thesis (docs/method.md cites it), never computed here;
the report labels them "thesis". Where the thesis's items are not in this catalogue the closest
one stands in, as noted: orion pie -> choco_pie_box, window spray -> bleach_cleanser.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pack_cell.config import load_cell_config

Ref = dict[str, tuple[float | None, float | None]]  # label ("figure", "mean", "SD") -> (MS, MD)


@dataclass(frozen=True)
class SingleCase:
    item: str
    scene: tuple[str, ...]
    thesis: dict[str, Ref] = field(default_factory=dict)  # model -> reference rows
    note: str = ""


SINGLE_CASES: tuple[SingleCase, ...] = (
    SingleCase(
        "chips_can",
        ("bleach_cleanser", "sugar_box", "apple", "orange"),
        {"developed": {"figure": (0.109, 0.309), "mean": (0.135, 0.291), "SD": (0.036, 0.020)}},
        "Thesis figure 3.1 / table 3.1 (developed model only).",
    ),
    SingleCase(
        "bleach_cleanser",
        ("sugar_box", "chips_can", "banana"),
        {
            "baseline": {"figure": (0.259, 0.174), "mean": (0.195, 0.206), "SD": (0.075, 0.029)},
            "developed": {"figure": (0.162, 0.189), "mean": (0.182, 0.244), "SD": (0.055, 0.069)},
        },
        "Thesis figure 3.2 / table 3.2 (its scene text is garbled; sugar box, chips can and banana per the "
        "figure discussion).",
    ),
    SingleCase(
        "apple",
        ("sugar_box", "cracker_box", "apple"),
        {"baseline": {"figure": (0.278, None)}, "developed": {"figure": (0.173, None)}},
        "Thesis figure 3.3: the special case (soft item, hard stackable items): the thesis counts all "
        "scene items as the apple's class, so its MD is n.a. Here that holds for placements on top of "
        "the boxes; on the floor the classes are strict, as the rule's (docs/method.md).",
    ),
    SingleCase("pudding_box", ("cracker_box", "peach", "bleach_cleanser"), note="Not in the thesis."),
    SingleCase(
        "orange", ("chips_can", "lemon", "pear", "sugar_box", "bleach_cleanser"), note="Not in the thesis."
    ),
)

NOVEL_SCENE = ("pudding_box", "apple", "bleach_cleanser", "chips_can")
NOVEL_CASES: tuple[SingleCase, ...] = (
    SingleCase(
        "choco_pie_box",
        NOVEL_SCENE,
        {"developed": {"figure": (0.155, 0.249), "mean": (0.131, 0.287), "SD": (0.023, 0.042)}},
        "Thesis figure 3.4 / table 3.3 (orion pie; choco_pie_box here), soft.",
    ),
    SingleCase(
        "cleanser_bottle",
        NOVEL_SCENE,
        {"developed": {"figure": (0.104, 0.296), "mean": (0.152, 0.298), "SD": (0.053, 0.010)}},
        "Thesis figure 3.5 / table 3.4 (cleanser), hard.",
    ),
)


@dataclass(frozen=True)
class RealCase:
    item: str
    scene: tuple[str, ...]


REAL_CASES: tuple[RealCase, ...] = (
    RealCase("bleach_cleanser", ("chips_can",)),  # figure 3.6
    RealCase("orange", ("orange", "orange", "cracker_box", "bleach_cleanser")),  # figure 3.7 (window spray)
    RealCase("chips_can", ("orange", "orange", "chips_can", "bleach_cleanser")),  # figure 3.8
)

Rows = tuple[tuple[str, float | None, float | None], ...]


@dataclass(frozen=True)
class ListOrder:
    items: tuple[str, ...]
    thesis_during: dict[str, Rows] = field(default_factory=dict)
    thesis_after: dict[str, Rows] = field(default_factory=dict)
    note: str = ""


LIST_ORDERS: tuple[ListOrder, ...] = (
    ListOrder(
        ("gelatin_box", "chips_can", "bleach_cleanser"),
        {"developed": (("bleach_cleanser", 0.153, 0.274),)},
        note="Thesis figure 3.9 (developed model).",
    ),
    ListOrder(
        load_cell_config().thesis_order,
        {
            "developed": (
                ("bleach_cleanser", 0.249, 0.321),
                ("pudding_box", 0.193, 0.258),
                ("chips_can", 0.121, 0.153),
                ("peach", 0.053, None),
                ("orange", 0.057, 0.240),
                ("mean", 0.155, 0.243),
            ),
            "baseline": (
                ("bleach_cleanser", 0.175, 0.109),
                ("pudding_box", 0.296, 0.241),
                ("chips_can", 0.224, 0.139),
                ("peach", 0.140, 0.036),
                ("orange", 0.298, 0.139),
                ("mean", 0.227, 0.133),
            ),
        },
        {
            "developed": (
                ("sugar_box", 0.217, 0.230),
                ("apple", 0.057, 0.207),
                ("bleach_cleanser", 0.121, 0.258),
                ("pudding_box", 0.193, 0.153),
                ("chips_can", 0.121, 0.153),
                ("peach", 0.053, None),
                ("orange", 0.057, 0.240),
                ("mean", 0.127, 0.207),
            ),
            "baseline": (
                ("sugar_box", 0.175, 0.139),
                ("apple", 0.140, 0.110),
                ("bleach_cleanser", 0.175, 0.110),
                ("pudding_box", 0.220, 0.189),
                ("chips_can", 0.224, 0.036),
                ("peach", 0.140, 0.036),
                ("orange", 0.298, 0.139),
                ("mean", 0.196, 0.108),
            ),
        },
        "Thesis figures 3.10-3.11, tables 3.5-3.7.",
    ),
    ListOrder(
        (
            "apple",
            "orange",
            "apple",
            "bleach_cleanser",
            "apple",
            "apple",
            "orange",
            "chips_can",
            "peach",
            "peach",
        ),
        thesis_after={"developed": (("mean", 0.102, 0.210),), "baseline": (("mean", 0.131, 0.159),)},
        note="Thesis figure 3.12 / table 3.8: eight soft and two hard items.",
    ),
)
