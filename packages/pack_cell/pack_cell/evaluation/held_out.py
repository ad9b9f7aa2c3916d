"""Items the models never saw, and training items in a colour that no longer tells their class.

Thesis 3.4 in the form a new user meets it: each held-out family (in a held-out look) and each of
several table 2.1 items recoloured in one solid colour is placed by each model in 10 scenes that
hold both classes (a hard nonstackable item, another hard item, two soft items, in their catalogue
look), and MS < MD is counted (eq. 3.3; the special case where a soft item rests on a hard
stackable item). A model that learned colour as a
stand-in for the class fails the recoloured cases though it knows the shapes.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from pack_cell.evaluation.experiment_figures import save_placement_png
from pack_cell.evaluation.experiments import Evaluation, Section, Table, pct
from pack_cell.evaluation.placers import Placement
from pack_sim.assets.catalogue import CATALOGUE, HELD_OUT_FAMILIES, TRAINING_ITEMS
from pack_sim.assets.item_spec import ItemSpec
from pack_sim.assets.variants import HELD_OUT_VARIANTS, recoloured_name, variant_name

RECOLOURED = (
    "chips_can",
    "bleach_cleanser",
    "cracker_box",
    "sugar_box",
    "apple",
    "banana",
    "pudding_box",
    "lemon",
)
"""The table 2.1 items the recoloured cases take, every label group."""
SCENE_SEED = 30_000


def held_out_cases(seed: int) -> list[tuple[str, str]]:
    """(kind, acting item name): every held-out family in a held-out look, and the recoloured items."""
    rng = np.random.default_rng([seed, SCENE_SEED])
    cases = [
        ("held-out family", variant_name(f, HELD_OUT_VARIANTS[k % len(HELD_OUT_VARIANTS)]))
        for k, f in enumerate(HELD_OUT_FAMILIES)
    ]
    for name in RECOLOURED:
        colour = "".join(f"{int(c):02x}" for c in rng.integers(0, 256, 3))
        cases.append(("recoloured", recoloured_name(name, colour)))
    return cases


def both_class_scene(rng: np.random.Generator) -> list[str]:
    """A hard nonstackable item, another hard item and two soft ones (table 2.1, catalogue look)."""
    hard = [n for n in TRAINING_ITEMS if CATALOGUE[n].hard]
    soft = [n for n in TRAINING_ITEMS if not CATALOGUE[n].hard]
    nonstackable = [n for n in hard if not CATALOGUE[n].stackable]
    return [str(rng.choice(nonstackable)), str(rng.choice(hard)), *(str(s) for s in rng.choice(soft, 2))]


def held_out_items(ev: Evaluation) -> Section:
    repeats = 2 if ev.quick else 10
    cases = held_out_cases(ev.seed)[:: 4 if ev.quick else 1]
    section = Section(
        "held_out",
        "Held-out families and recoloured items (thesis 3.4, off the training distribution)",
        f"Each acting item placed by each model in {repeats} scenes holding both classes (a hard "
        "nonstackable item, another hard item, two soft items, catalogue look; scene seeds "
        f"{ev.seed + SCENE_SEED}..). Held-out families wear a held-out look; recoloured items are table "
        "2.1 items in one solid colour. MS < MD: eq. 3.3 at the predicted position (the special case where "
        "a soft item rests on a hard stackable item).",
    )
    return both_class_placements(ev, section, cases, repeats, "held_out")


def own_items(catalogue: dict[str, ItemSpec]) -> list[str]:
    """The items a catalogue file adds to (or changes in) the built-in catalogue."""
    return [name for name, spec in catalogue.items() if CATALOGUE.get(name) != spec]


def user_items(ev: Evaluation, names: list[str]) -> Section:
    """Your own items (a --catalogue file's) the way held_out evaluates the held-out families."""
    if not names:
        raise ValueError("the items experiment needs --catalogue FILE with at least one item of your own")
    repeats = 2 if ev.quick else 10
    section = Section(
        "items",
        "Your own items (the catalogue file's), as held_out evaluates the held-out families",
        f"Each item of the catalogue file placed by each model in {repeats} scenes holding both classes (a "
        "hard nonstackable item, another hard item, two soft items of table 2.1, catalogue look; scene "
        f"seeds {ev.seed + SCENE_SEED}..). MS < MD: eq. 3.3 at the predicted position (the special case "
        "where a soft item rests on a hard stackable item). Its class is the catalogue file's: the model "
        "sees only the cloud.",
    )
    cases = [("your item", name) for name in names]
    return both_class_placements(ev, section, cases, repeats, "items")


def both_class_placements(
    ev: Evaluation, section: Section, cases: list[tuple[str, str]], repeats: int, figures: str
) -> Section:
    """Each (kind, item) placed by each model in ``repeats`` both-class scenes: MS < MD and stable
    and plausible per item, a figure of its first scene, and a finding per kind."""
    rows = []
    for k, (kind, item) in enumerate(tqdm(cases, desc=section.name.replace("_", " "), leave=False)):
        by_model: dict[str, list[Placement]] = {m: [] for m in ev.models}
        for r in range(repeats):
            scene = both_class_scene(np.random.default_rng([ev.seed, SCENE_SEED, k, r]))
            for model, placer in ev.models.items():
                ev.sim.reset(seed=ev.seed + SCENE_SEED + 100 * k + r, items=scene)
                by_model[model].append(placer.place(ev.sim, item, ev.seed + r))
        result = {}
        for model, placements in by_model.items():
            defined = [p for p in placements if p.distances.ms_lt_md is not None]
            result[model] = {
                "ms_lt_md": sum(bool(p.distances.ms_lt_md) for p in defined),
                "defined": len(defined),
                "success": sum(p.success for p in placements),
                "n": len(placements),
                "placements": [p.row() for p in placements],
            }
            rows.append(
                [
                    f"{item} ({kind})",
                    model,
                    pct(result[model]["ms_lt_md"], len(defined)),
                    pct(result[model]["success"], len(placements)),
                ]
            )
        section.results[item] = {"kind": kind, "models": result}
        figure = ev.figure(f"{figures}_{k:02d}.png")
        save_placement_png(figure, [ps[0] for ps in by_model.values()], f"{item} ({kind})")
        section.figures.append(ev.rel(figure))
    section.tables.append(
        Table(
            "MS < MD and stable-and-plausible placements",
            ["acting item", "model", "MS < MD", "stable and plausible"],
            rows,
        )
    )
    for kind in dict.fromkeys(kind for kind, _ in cases):
        d = [v["models"]["developed"] for v in section.results.values() if v["kind"] == kind]
        if not d:
            continue
        enough = sum(r["ms_lt_md"] >= 0.9 * r["defined"] for r in d)
        section.findings.append(
            f"{kind}: the developed model has MS < MD in at least 9 of 10 scenes for {enough} of "
            f"{len(d)} items (target: all); {sum(r['ms_lt_md'] for r in d)}/{sum(r['defined'] for r in d)} "
            "scenes in all."
        )
    return section
