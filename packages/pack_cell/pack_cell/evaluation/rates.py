"""Success rates of single placements, in distribution and off it, side by side.

Each scene of each set (pack_cell.evaluation.scene_sets) is built once per placer from the same
seed and gets its acting item placed; rates come with 95 % Wilson intervals and the developed
model's gap to the baseline with a Newcombe interval. The unit of work, one scene for some
placers, is ``rate_scene``: a plain function of its indices, so a Ray cluster can run the scenes
(pack_cell.evaluation.fanout) and give the same rows as this process. Each placer's row of a
scene is journalled on its own, so a new developed checkpoint reruns only its own placements.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence

from pack_cell.evaluation.experiment_figures import save_checks_png, save_rates_png
from pack_cell.evaluation.experiments import Evaluation, Section, Table
from pack_cell.evaluation.journal import Journal, NoJournal
from pack_cell.evaluation.placers import Placer
from pack_cell.evaluation.scene_sets import EMPTY_SHARE, ORDER_SHARE, SCENE_SETS, SceneSet
from pack_cell.evaluation.statistics import difference_interval, wilson_interval
from pack_cell.evaluation.twin_placers import (
    CHECK_COUNTS,
    FIDELITY_COLUMNS,
    FIDELITY_NOTE,
    fidelity,
    fidelity_table_rows,
    success_after,
)
from pack_sim.plausibility import FLOOR_FAILURES

RATE_METRICS = ("stable", "ms_lt_md", "plausible", "stable_and_plausible")


def failure_summary(by_clause: Counter, by_failure: Counter) -> str:
    """'near_same 45 (away_from_class 24, closer_to_other 19, near_other 2), unstable 29': the
    failed placements by deciding clause, the floor clauses split by why they failed."""
    parts = []
    for clause, k in by_clause.most_common():
        why = sorted(((f, n) for (c, f), n in by_failure.items() if c == clause), key=lambda t: -t[1])
        parts.append(f"{clause} {k}" + (f" ({', '.join(f'{f} {n}' for f, n in why)})" if why else ""))
    return ", ".join(parts) or "none"


def scene_set(name: str) -> SceneSet:
    return next(s for s in SCENE_SETS if s.name == name)


def rate_scene(ev: Evaluation, placers: dict[str, Placer], set_name: str, index: int) -> dict[str, dict]:
    """Scene ``index`` of a set, placed by each of ``placers`` (each on the scene built afresh from
    its seed, so which others ran does not matter): one result row per placer."""
    chosen = scene_set(set_name)
    scene = chosen.scene(ev.seed, index)
    seed = ev.seed + chosen.seed_offset + index
    rows = {}
    for name, placer in placers.items():
        ev.sim.reset(seed=seed, items=list(scene.items), mode=scene.mode)
        placer.begin(scene.items)
        row = placer.place(ev.sim, scene.acting, seed).row()
        rows[name] = row | {"set": set_name, "index": index, "scene_kind": scene.kind}
    return rows


def rate_with_interval(k: int, n: int) -> dict:
    """k of n as a rate with its 95 % Wilson interval."""
    low, high = wilson_interval(k, n) if n else (0.0, 0.0)
    return {"k": k, "n": n, "rate": k / n if n else 0.0, "low": low, "high": high}


def rates_of(rows: Sequence[dict]) -> dict[str, dict]:
    """Each of RATE_METRICS with its Wilson interval (MS < MD over the rows where it is defined),
    and the empty-box scenes whose item went stably and plausibly into a corner."""
    defined = [r for r in rows if r["ms_lt_md"] is not None]
    empty = [r for r in rows if r.get("scene_kind") == "empty"]
    return {
        "stable": rate_with_interval(sum(r["stable"] for r in rows), len(rows)),
        "ms_lt_md": rate_with_interval(sum(bool(r["ms_lt_md"]) for r in defined), len(defined)),
        "plausible": rate_with_interval(sum(r["plausible"] for r in rows), len(rows)),
        "stable_and_plausible": rate_with_interval(
            sum(r["stable"] and r["plausible"] for r in rows), len(rows)
        ),
        "empty_box_corner": rate_with_interval(
            sum(r["stable"] and r["plausible"] and r["clause"] == "corner" for r in empty), len(empty)
        ),
    }


def success_by_checks(rows: Sequence[dict], counts: Sequence[int] = CHECK_COUNTS) -> dict[int, dict]:
    """Stable and plausible against the number of checks the twin may make, over the rows it checked."""
    checked = [r["twin"]["checks"] for r in rows if (r.get("twin") or {}).get("checks")]
    return {n: rate_with_interval(sum(success_after(c, n) for c in checked), len(checked)) for n in counts}


def feasible_scenes(by_placer: dict[str, list[dict]]) -> list[int] | None:
    """Indices of the scenes the oracle solved (stable and plausible), or None without an oracle:
    where it found nothing, no placer could be right, as with the orders it cannot complete."""
    if "oracle" not in by_placer:
        return None
    return [i for i, r in enumerate(by_placer["oracle"]) if r["stable"] and r["plausible"]]


def against(value: float, target: float) -> str:
    """'met', or by how many points a rate misses its target."""
    return "met" if value >= target else f"missed by {100 * (target - value):.1f} points"


def cell(r: dict) -> str:
    if not r["n"]:
        return "n.a. (n=0)"
    return f"{100 * r['rate']:.1f} % [{100 * r['low']:.1f}, {100 * r['high']:.1f}] (n={r['n']})"


RunScenes = Callable[[str, list[int], Sequence[str]], Iterable[dict[str, dict]]]
"""(set name, scene indices, placer names) -> one rate_scene result of those placers per index, in
order, as each lands."""


def success_rates(
    ev: Evaluation,
    placers: dict[str, Placer],
    run_scenes: RunScenes | None = None,
    journal: Journal | NoJournal | None = None,
) -> Section:
    n_scenes = 8 if ev.quick else 200
    run_scenes = run_scenes or (
        lambda name, indices, names: (
            rate_scene(ev, {n: placers[n] for n in names}, name, i) for i in indices
        )
    )
    journal = NoJournal() if journal is None else journal
    section = Section(
        "rates",
        "Success rates in distribution, held out and recoloured",
        f"{n_scenes} scenes per set, each with one acting item placed by every placer: the developed model "
        "and the baseline (thesis algorithm 1: the best point, no retries), random_stable (random positions "
        "until a simulated drop is stable) and oracle (the plausibility rule with full state over every "
        "corner, a 1 cm floor grid and every stackable top, simulated best first). "
        f"{100 * EMPTY_SHARE:.0f} % of the scenes are empty boxes and {100 * ORDER_SHARE:.0f} % the "
        "first 1-9 items of an order, as in training. Sets: "
        + "; ".join(f"**{s.name}**: {s.title}" for s in SCENE_SETS)
        + ". Stable: came to rest in the box; MS < MD: where both classes are present (the special case "
        "where a soft item rests on a hard stackable item); plausible: the data's rule where the item came "
        "to rest (never when unstable). "
        "Intervals: 95 % (Wilson; Newcombe for differences).",
    )
    rates: dict[str, dict[str, dict]] = {}
    for chosen in SCENE_SETS:
        by_placer = {
            placer: journal.collect(
                [f"rates/{chosen.name}/{i}/{journal.placer(placer)}" for i in range(n_scenes)],
                lambda indices, name=chosen.name, placer=placer: (
                    rows[placer] for rows in run_scenes(name, indices, (placer,))
                ),
                f"rates: {chosen.name}, {placer}",
            )
            for placer in placers
        }
        rates[chosen.name] = {name: rates_of(rows) for name, rows in by_placer.items()}
        feasible = feasible_scenes(by_placer)
        if feasible is not None:
            for name, rows in by_placer.items():
                solved_rows = [rows[i] for i in feasible]
                rates[chosen.name][name]["feasible"] = rates_of(solved_rows)["stable_and_plausible"]
        section.results.setdefault("placements", {})[chosen.name] = by_placer
        section.tables.append(
            Table(
                f"{chosen.name}: {chosen.title}",
                ["placer", *RATE_METRICS, "empty box: corner"],
                [
                    [name, *(cell(r[m]) for m in (*RATE_METRICS, "empty_box_corner"))]
                    for name, r in rates[chosen.name].items()
                ],
            )
        )
    section.results["rates"] = rates
    side = [
        [name, *(cell(rates[s.name][name]["stable_and_plausible"]) for s in SCENE_SETS)] for name in placers
    ]
    with_oracle = "oracle" in placers
    if with_oracle:
        side += [
            [f"{name}, oracle-solved scenes", *(cell(rates[s.name][name]["feasible"]) for s in SCENE_SETS)]
            for name in placers
            if name != "oracle"
        ]
    section.tables.insert(
        0,
        Table(
            "Stable and plausible, side by side",
            ["placer", *(s.name for s in SCENE_SETS)],
            side,
            "oracle-solved scenes: only the scenes where the oracle found a stable and plausible place "
            "(where it found none, no placer could be right)."
            if with_oracle
            else "",
        ),
    )
    gaps = []
    for s in SCENE_SETS:
        a, b = (
            rates[s.name]["developed"]["stable_and_plausible"],
            rates[s.name]["baseline"]["stable_and_plausible"],
        )
        d, low, high = difference_interval(a["k"], a["n"], b["k"], b["n"])
        gaps.append([s.name, f"{100 * d:+.1f} points", f"[{100 * low:+.1f}, {100 * high:+.1f}]"])
        section.results.setdefault("gaps", {})[s.name] = {"difference": d, "low": low, "high": high}
    section.tables.insert(
        1,
        Table("Developed minus baseline, stable and plausible", ["set", "difference", "95 % interval"], gaps),
    )
    why = []
    for s in SCENE_SETS:
        for name in ("developed", "baseline"):
            placed = section.results["placements"][s.name][name]
            rows = [r for r in placed if not (r["stable"] and r["plausible"])]
            failed = Counter(r["clause"] for r in rows)
            section.results.setdefault("failures", {}).setdefault(s.name, {})[name] = dict(failed)
            # journals written before Verdict.failure existed have no "failure" field
            detail = Counter((r["clause"], r.get("failure", "")) for r in rows if r.get("failure"))
            section.results.setdefault("floor_failures", {}).setdefault(s.name, {})[name] = {
                f"{c}/{f}": k for (c, f), k in detail.items()
            }
            why.append([s.name, name, failure_summary(failed, detail)])
    section.tables.insert(
        2,
        Table(
            "Why placements failed: the deciding clause of the rule",
            ["set", "model", "failed placements by clause"],
            why,
            "unstable: toppled, kept moving or left the box; contact / overhang: touches or hangs over the "
            "other class; near_same / far_from_other / corner: on the floor in the wrong place (in brackets "
            "why: " + "; ".join(f"{k}: {v}" for k, v in FLOOR_FAILURES.items()) + "); on_item: on an item "
            "it may not rest on; outside_box: came to rest outside and was taken out.",
        ),
    )
    twin_names = [n for n in placers if "+twin" in n]
    if twin_names:
        every = {
            n: [r for s in SCENE_SETS for r in section.results["placements"][s.name][n]] for n in twin_names
        }
        section.results["twin_fidelity"] = {n: fidelity(rows) for n, rows in every.items()}
        section.tables.append(
            Table(
                "The twin against the simulator", FIDELITY_COLUMNS, fidelity_table_rows(every), FIDELITY_NOTE
            )
        )
        curves = {n: success_by_checks(rows) for n, rows in every.items()}
        section.results["success_by_checks"] = curves
        figure = ev.figure("rates_by_checks.png")
        save_checks_png(figure, curves, f"stable and plausible against checks, {n_scenes} scenes x 3 sets")
        section.figures.append(ev.rel(figure))
    figure = ev.figure("rates_by_set.png")
    save_rates_png(
        figure,
        {s.name: {p: rates[s.name][p]["stable_and_plausible"] for p in placers} for s in SCENE_SETS},
        list(placers),
        f"stable and plausible over {n_scenes} scenes per set",
    )
    section.figures.append(ev.rel(figure))
    dev = {s.name: rates[s.name]["developed"] for s in SCENE_SETS}
    inside = dev["in_distribution"]["stable_and_plausible"]
    gap = section.results["gaps"]["in_distribution"]["difference"]
    section.findings.append(
        f"In distribution the developed model is stable and plausible in {cell(inside)} "
        f"(target >= 95 %: {against(inside['rate'], 0.95)}), {100 * gap:+.1f} points against the baseline "
        f"(target >= +30: {against(gap, 0.3)})."
    )
    solved = dev["in_distribution"].get("feasible")
    if solved:
        section.findings[-1] += f" On the {solved['n']} scenes the oracle solves: {cell(solved)}."
    held = dev["held_out"]["plausible"]
    section.findings.append(
        f"Held out it is plausible in {cell(held)} (target >= 90 %: {against(held['rate'], 0.9)}); "
        f"recoloured, stable and plausible in {cell(dev['recoloured']['stable_and_plausible'])}."
    )
    return section
