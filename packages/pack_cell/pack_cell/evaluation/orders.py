"""Whole orders from an empty box: what a customer meets.

Random 10-item orders of the table 2.1 items and the thesis's 7-item order, each packed item by
item into an empty box by each placer, on past a failure (a failed item stays where it fell, as in
a cell without a person to fix it). Per order: which items were placed stably and plausibly, how
many before the first failure, whether the first item went into a corner. An order the oracle
cannot complete counts as infeasible; the models' completion is reported against the feasible
orders. ``order_run`` is the unit of work (one order, one placer: the cell's one order loop,
``placement_loop.pack_order``, with the placer placing each item), a plain function of its
indices, so a Ray cluster can run the orders (pack_cell.evaluation.fanout). With ``ev.record``
(``--record``) each order that failed is also a 3D recording (``pack_cell.cell_view``) of its items,
as the packer writes one: ``<out>/recordings/<placer>/order_<index>_<items>.rrd``.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from pack_cell.evaluation.experiment_figures import (
    SECOND_ITEM_KINDS,
    save_gaps_png,
    save_rates_png,
    save_second_item_png,
)
from pack_cell.evaluation.experiments import Evaluation, Section, Table
from pack_cell.evaluation.journal import Journal, NoJournal
from pack_cell.evaluation.placers import Placement, Placer
from pack_cell.evaluation.rates import against, cell, rate_with_interval
from pack_cell.evaluation.statistics import mean_interval
from pack_cell.evaluation.twin_placers import FIDELITY_COLUMNS, FIDELITY_NOTE, fidelity, fidelity_table_rows
from pack_cell.placement_loop import failed_item, pack_order
from pack_sim.assets.catalogue import TRAINING_ITEMS
from pack_sim.geometry import wall_gaps
from pack_sim.plausibility import RuleConfig, SceneItem

ORDER_SEED = 20_000
CORNER_TOLERANCE = RuleConfig().corner_tolerance  # the rule's corner: both wall gaps within this (m)


def random_orders(seed: int, n: int, length: int) -> list[list[str]]:
    return [
        [str(x) for x in np.random.default_rng(seed + ORDER_SEED + j).choice(TRAINING_ITEMS, length)]
        for j in range(n)
    ]


def first_wall_gap(ev: Evaluation) -> float | None:
    """The farther of the two wall gaps (m) of the only item in the box at rest (the rule's corner
    wants both within its tolerance), or None when the item left the box."""
    states = ev.sim.item_states()
    if len(states) != 1:
        return None
    first = SceneItem.from_state(states[0])
    return float(max(wall_gaps(first.position, first.size, first.yaw, ev.sim.world.box)))


def order_run(ev: Evaluation, placer: Placer, items: Sequence[str], index: int) -> dict:
    """Pack one order from an empty box, on past a failure; every item's result row."""
    ev.sim.reset(seed=ev.seed + ORDER_SEED + index, items=[])
    placer.begin([])
    gap: list[float | None] = [None]
    view = OrderView(ev, placer.name, items, index) if ev.record is not None else None
    placed: list[Placement] = []

    def place(i: int, item: str) -> dict:
        placed.append(placer.place(ev.sim, item, ev.seed + ORDER_SEED + 100 * index + i))
        return placed[-1].row()

    def after(i: int, _row: dict) -> None:
        if i == 0:
            gap[0] = first_wall_gap(ev)
        if view is not None:
            view.step(i, placed[-1])

    try:
        rows, _ = pack_order(items, place, on_item=after)
    finally:
        ok_so_far = [p.success for p in placed]
        recording = view.finish(keep=not all(ok_so_far) or len(placed) < len(items)) if view else ""
    ok = [r["stable"] and r["plausible"] for r in rows]
    return ({"recording": recording} if recording else {}) | {
        "order": list(items),
        "success": ok,
        "before_failure": ok.index(False) if False in ok else len(ok),
        "completed": all(ok),
        "first_in_corner": bool(ok[0] and rows[0]["clause"] == "corner"),
        "first_wall_gap": gap[0],
        "rows": rows,
    }


class OrderView:
    """One whole order's 3D recording, written aside while it packs and kept only if it failed."""

    def __init__(self, ev: Evaluation, placer: str, items: Sequence[str], index: int) -> None:
        from pack_cell.cell_view import CellView

        assert ev.record is not None
        digest = hashlib.sha1("-".join(items).encode()).hexdigest()[:6]
        folder = ev.record / placer.replace("/", "_")
        self.path = folder / f"order_{index:02d}_{digest}.rrd"
        self.staging = folder / f".{self.path.name}.part"
        self.ev, self.placer, self.index = ev, placer, index
        self.order_id = f"{placer}/order_{index:02d}"
        self.view = CellView(self.order_id, ev.sim.world.box, path=self.staging)

    def step(self, i: int, p: Placement) -> None:
        """Item ``i`` as placed: the scene cloud after its drop (rendered), its heatmap and top
        candidates where the placer is a model, the item where it came to rest."""
        sim = self.ev.sim
        spec = sim.library.spec(p.item)
        item = dataclasses.replace(
            failed_item(self.order_id, i, spec, "", 0.0),
            placed=True,
            x=p.xy[0],
            y=p.xy[1],
            yaw=p.yaw,
            score=0.0,
            stable=p.stable,
            plausible=p.plausible,
            clause=p.clause,
            ms=p.distances.ms,
            md=p.distances.md,
            ms_lt_md=p.distances.ms_lt_md,
            final_position=tuple(p.outcome.final_position),
            error="" if p.success else f"{'unstable' if not p.stable else 'not plausible'} ({p.clause})",
        )
        cloud = sim.observe(seed=i, instances=False).cloud
        heatmap, candidates = None, ()
        if p.heatmap is not None:
            heatmap = (p.heatmap.xyz, p.heatmap.scores)
            candidates = p.heatmap.candidates(5)
            item = dataclasses.replace(item, score=float(candidates[0].score) if candidates else 0.0)
        text = (
            f"### {i + 1}. {p.item} ({'hard' if p.hard else 'soft'}), {self.placer}\n\n"
            f"- at ({p.xy[0]:+.3f}, {p.xy[1]:+.3f}) m: **{'right' if p.success else 'WRONG'}**, "
            f"{'stable' if p.stable else 'unstable'}, {'plausible' if p.plausible else 'not plausible'} "
            f"({p.clause or '-'}), support {p.outcome.support or '-'}"
        )
        self.view.step(
            item,
            size=spec.size,
            colors=spec.colors,
            scene=(cloud.xyz, cloud.rgb),
            heatmap=heatmap,
            candidates=candidates,
            text=text,
        )

    def finish(self, keep: bool) -> str:
        """Close the recording; keep it under its name (failed orders) or drop it. Its path
        relative to the evaluation's folder, or ""."""
        self.view.close()
        if not keep:
            self.staging.unlink(missing_ok=True)
            return ""
        self.staging.replace(self.path)
        return (
            str(Path(self.path).relative_to(self.ev.out))
            if self.path.is_relative_to(self.ev.out)
            else str(self.path)
        )


RunOrders = Callable[[str, list[tuple[int, list[str]]]], Iterable[dict]]
"""(placer name, (index, order) pairs) -> one order_run result per pair, in order, as each lands."""


def mean_cell(m: dict) -> str:
    return f"{m['mean']:.2f} [{m['low']:.2f}, {m['high']:.2f}]"


def gap_summary(runs: Sequence[dict]) -> dict:
    """The first items' farther wall gaps (m): median, quartiles, and how many within the rule's
    corner tolerance, over the orders whose first item stayed in the box."""
    gaps = [r["first_wall_gap"] for r in runs if r.get("first_wall_gap") is not None]
    if not gaps:
        return {"n": 0, "gaps": []}
    q1, median, q3 = (float(v) for v in np.percentile(gaps, [25, 50, 75]))
    within = sum(g <= CORNER_TOLERANCE for g in gaps)
    return {"n": len(gaps), "median": median, "q1": q1, "q3": q3, "within": within, "gaps": gaps}


def gap_cell(g: dict) -> str:
    if not g["n"]:
        return "n.a."
    return (
        f"{100 * g['median']:.1f} cm [{100 * g['q1']:.1f}, {100 * g['q3']:.1f}], "
        f"{g['within']}/{g['n']} within {100 * CORNER_TOLERANCE:.0f} cm"
    )


def second_item(runs: Sequence[dict]) -> dict:
    """The second item of each order whose first went right, split by whether the two share a class
    (hard or soft): how often it went right, and how far its aim was from the first item's (m,
    centres; median). With one item in the box, the rule wants a same-class item beside it and an
    other-class one far from it, so this shows whether a placer tells the two apart."""
    split: dict[str, list[tuple[bool, float]]] = {key: [] for key in SECOND_ITEM_KINDS}
    for r in runs:
        if len(r["rows"]) < 2 or not r["success"][0]:
            continue
        first, second = r["rows"][:2]
        key = "same_class" if first["hard"] == second["hard"] else "other_class"
        split[key].append(
            (bool(r["success"][1]), float(np.hypot(second["x"] - first["x"], second["y"] - first["y"])))
        )
    return {
        key: {
            "right": rate_with_interval(sum(ok for ok, _ in v), len(v)),
            "distance_median": float(np.median([d for _, d in v])) if v else None,
            "aims": v,
        }
        for key, v in split.items()
    }


def second_item_cell(s: dict) -> str:
    d = s["distance_median"]
    return f"{cell(s['right'])}; aimed {'n.a.' if d is None else f'{100 * d:.0f} cm'} from the first"


def summary(runs: Sequence[dict], feasible: Sequence[bool]) -> dict:
    counts = [r["before_failure"] for r in runs]
    m, low, high = mean_interval(counts)
    on_feasible = [r for r, f in zip(runs, feasible) if f]
    return {
        "first_wall_gap": gap_summary(runs),
        "before_failure": {"mean": m, "low": low, "high": high, "counts": counts},
        "completed": rate_with_interval(sum(r["completed"] for r in runs), len(runs)),
        "completed_of_feasible": rate_with_interval(
            sum(r["completed"] for r in on_feasible), len(on_feasible)
        ),
        "first_in_corner": rate_with_interval(sum(r["first_in_corner"] for r in runs), len(runs)),
        "second_item": second_item(runs),
        "items_placed": rate_with_interval(
            sum(sum(r["success"]) for r in runs), sum(len(r["success"]) for r in runs)
        ),
        "first_failures": dict(
            Counter(
                f"{r['order'][r['before_failure']]}: {r['rows'][r['before_failure']]['clause']}"
                for r in runs
                if not r["completed"]
            ).most_common()
        ),
    }


def whole_orders(
    ev: Evaluation,
    placers: dict[str, Placer],
    thesis_order: Sequence[str],
    run_orders: RunOrders | None = None,
    journal: Journal | NoJournal | None = None,
) -> Section:
    n_orders, length = (2, 4) if ev.quick else (30, 10)
    orders = random_orders(ev.seed, n_orders, length)
    run_orders = run_orders or (lambda name, todo: (order_run(ev, placers[name], o, j) for j, o in todo))
    journal = NoJournal() if journal is None else journal

    def packed(name: str, todo: list[tuple[int, list[str]]]) -> list[dict]:
        return journal.collect(
            [f"orders/{journal.placer(name)}/{j}:{'-'.join(o)}" for j, o in todo],
            lambda positions: run_orders(name, [todo[k] for k in positions]),
            f"orders: {name}",
        )

    section = Section(
        "orders",
        "Whole orders from an empty box",
        f"{n_orders} random orders of {length} table 2.1 items (seeds {ev.seed + ORDER_SEED}..) and the "
        f"thesis's {len(thesis_order)}-item order, packed item by item into an empty box by each placer, "
        "on past a failure. Models: thesis algorithm 1 (the best point, no retries) and with retries "
        "(the next "
        "candidates after an unstable drop, as packer_node's retries). Success: the item came to rest "
        "stably and plausibly. Feasible: the oracle completes the order; 'of feasible' counts the models' "
        "completed orders among those.",
    )
    runs = {name: packed(name, list(enumerate(orders))) for name in placers}
    feasible = [r["completed"] for r in runs["oracle"]] if "oracle" in runs else [True] * n_orders
    stats = {name: summary(r, feasible) for name, r in runs.items()}
    thesis_runs = {name: packed(name, [(0, list(thesis_order))])[0] for name in placers}
    section.results = {
        "orders": orders,
        "feasible": feasible,
        "summary": stats,
        "runs": runs,
        "thesis_order": thesis_runs,
    }
    section.tables.append(
        Table(
            f"{n_orders} random orders of {length} items ({sum(feasible)} feasible for the oracle)",
            [
                "placer",
                "items before the first failure",
                "completed",
                "completed of feasible",
                "first item in a corner",
                "first item's farther wall gap (median [quartiles])",
            ],
            [
                [
                    name,
                    mean_cell(s["before_failure"]),
                    cell(s["completed"]),
                    cell(s["completed_of_feasible"]),
                    cell(s["first_in_corner"]),
                    gap_cell(s["first_wall_gap"]),
                ]
                for name, s in stats.items()
            ],
            "The first item's farther wall gap: of the two gaps between its footprint at rest and the "
            "nearer x and y walls, the larger; the rule's corner wants it within "
            f"{100 * CORNER_TOLERANCE:.0f} cm.",
        )
    )
    section.tables.append(
        Table(
            f"The thesis order ({', '.join(thesis_order)})",
            ["placer", "stable and plausible", "per item"],
            [
                [
                    name,
                    f"{sum(r['success'])}/{len(r['success'])}",
                    " ".join("+" if ok else "-" for ok in r["success"]),
                ]
                for name, r in thesis_runs.items()
            ],
        )
    )
    section.tables.append(
        Table(
            "The second item, with the first placed right: of its class or of the other",
            ["placer", "same class as the first: right", "other class: right"],
            [
                [name, *(second_item_cell(s["second_item"][k]) for k in SECOND_ITEM_KINDS)]
                for name, s in stats.items()
            ],
            "With one item in the box the rule wants an item of its class beside it and one of the other "
            "class far from it; the distance is between the two aims (centres), median.",
        )
    )
    section.tables.append(
        Table(
            "Where the orders failed first (item: the deciding clause of the rule)",
            ["placer", "first failures"],
            [
                [name, ", ".join(f"{k} x{n}" for k, n in s["first_failures"].items()) or "none"]
                for name, s in stats.items()
            ],
        )
    )
    twin_names = [n for n in placers if "+twin" in n]
    if twin_names:
        every = {n: [row for r in runs[n] + [thesis_runs[n]] for row in r["rows"]] for n in twin_names}
        section.results["twin_fidelity"] = {n: fidelity(rows) for n, rows in every.items()}
        section.tables.append(
            Table(
                "The twin against the simulator, in the orders",
                FIDELITY_COLUMNS,
                fidelity_table_rows(every),
                FIDELITY_NOTE,
            )
        )
    figure = ev.figure("orders.png")
    save_rates_png(
        figure,
        {
            name: {m: s[m] for m in ("completed", "completed_of_feasible", "first_in_corner", "items_placed")}
            for name, s in stats.items()
        },
        ["completed", "completed_of_feasible", "first_in_corner", "items_placed"],
        f"{n_orders} orders of {length} items from an empty box",
    )
    section.figures.append(ev.rel(figure))
    figure = ev.figure("first_item_wall_gap.png")
    save_gaps_png(
        figure,
        {name: s["first_wall_gap"]["gaps"] for name, s in stats.items()},
        CORNER_TOLERANCE,
        f"first item of {n_orders} orders, empty box: its distance from the corner at rest",
    )
    section.figures.append(ev.rel(figure))
    figure = ev.figure("second_item.png")
    save_second_item_png(
        figure,
        {name: {k: v["aims"] for k, v in s["second_item"].items()} for name, s in stats.items()},
        f"the second item of {n_orders} orders, the first placed right",
    )
    section.figures.append(ev.rel(figure))
    if "developed" in stats:
        d = stats["developed"]
        share = d["completed_of_feasible"]
        section.findings.append(
            f"The developed model, no retries, completes {cell(share)} of the feasible orders "
            f"(target >= 90 %: {against(share['rate'], 0.9)}) and puts the first item into a corner in "
            f"{cell(d['first_in_corner'])} (target >= 95 %: {against(d['first_in_corner']['rate'], 0.95)}; "
            f"its farther wall gap {gap_cell(d['first_wall_gap'])}); "
            "the thesis order: "
            f"{sum(thesis_runs['developed']['success'])}/{len(thesis_order)} stable and plausible."
        )
    if "developed+twin" in stats:
        t = stats["developed+twin"]
        share = t["completed_of_feasible"]
        section.findings.append(
            f"With the twin checking the model's candidates (no retries) the cell completes {cell(share)} of "
            f"the feasible orders (target >= 90 %: {against(share['rate'], 0.9)}) and places "
            f"{cell(t['items_placed'])} of the order items right (target >= 98 %: "
            f"{against(t['items_placed']['rate'], 0.98)}); the thesis order: "
            f"{sum(thesis_runs['developed+twin']['success'])}/{len(thesis_order)}."
        )
    return section
