"""MS / MD of an evaluation's stored placements, judged again with today's special case.

Until issue 37 the thesis 3.3 special case (hard stackable items count as a soft item's class) was
applied to every placement of a soft item in a box holding a hard stackable item; it now applies
where the soft item came to rest on one (``pack_sim.plausibility.special_case_applies``), the
classes the rule judges by. This script reads an evaluation's results.json (every placement row
keeps its aim, its main support and the scene before it) and prints each MS / MD figure of the
report both ways: the stored one and the one judged again, without simulating anything.

    .venv/bin/python scripts/rejudge_ms_md.py docs/evaluation/results.json

A row keeps only its main support (a soft item resting partly on a hard stackable item and mostly
on the floor is judged on the floor here); the recorded scenes' item positions are not stored, so
the 'real' experiment is not judged again.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Iterable
from pathlib import Path

from pack_sim.plausibility import SceneItem, ms_md, special_case_applies


def rejudge(row: dict) -> dict:
    """The row's ms, md, ms_lt_md and special_case judged again (a copy of the row)."""
    scene = [
        SceneItem(s["name"], f"{s['name']}#{k}", s["hard"], s["stackable"], tuple(s["position"]), (0, 0, 0))
        for k, s in enumerate(row["scene"])
    ]
    support = row["support"].rsplit("#", 1)[0]
    supports = [s.instance for s in scene if s.name == support]
    d = ms_md((row["x"], row["y"]), row["hard"], scene, special_case_applies(row["hard"], supports, scene))
    return row | {"ms": d.ms, "md": d.md, "ms_lt_md": d.ms_lt_md, "special_case": d.special_case}


def _mean(values: Iterable[float | None]) -> str:
    v = [x for x in values if x is not None]
    return f"{sum(v) / len(v):.3f}" if v else "n.a."


def _count(rows: list[dict]) -> str:
    defined = [r for r in rows if r["ms_lt_md"] is not None]
    return f"{sum(r['ms_lt_md'] for r in defined)} / {len(defined)}"


def _pct(rows: list[dict]) -> str:
    defined = [r for r in rows if r["ms_lt_md"] is not None]
    k, n = sum(r["ms_lt_md"] for r in defined), len(defined)
    return f"{100 * k / n:.1f} % ({k} / {n})" if n else "n.a."


def cases(name: str, results: dict) -> list[str]:
    """The single / novel cases: mean MS / MD and MS < MD per model, stored -> judged again."""
    out = [f"## {name}: mean MS / MD; MS < MD (stored -> judged again)"]
    for case, data in results.items():
        for model, m in data["models"].items():
            old, new = m["placements"], [rejudge(r) for r in m["placements"]]
            out.append(
                f"{case} / {model}: {_mean(r['ms'] for r in old)} / {_mean(r['md'] for r in old)}; "
                f"{_count(old)} -> {_mean(r['ms'] for r in new)} / {_mean(r['md'] for r in new)}; "
                f"{_count(new)}"
            )
    return out


def held_out(results: dict) -> list[str]:
    out = ["## held_out: MS < MD per acting item (stored -> judged again)"]
    totals: dict[tuple[str, str], list[list[dict]]] = {}
    for case, data in results.items():
        for model, m in data["models"].items():
            old, new = m["placements"], [rejudge(r) for r in m["placements"]]
            out.append(f"{case} / {model}: {_count(old)} -> {_count(new)}")
            t = totals.setdefault((data["kind"], model), [[], []])
            t[0] += old
            t[1] += new
    for (kind, model), (old, new) in totals.items():
        out.append(f"all {kind} / {model}: {_count(old)} -> {_count(new)}")
    return out


def rates(results: dict) -> list[str]:
    out = ["## rates: MS < MD per set and placer (stored -> judged again)"]
    for set_name, by_placer in results["placements"].items():
        for placer, rows in by_placer.items():
            out.append(f"{set_name} / {placer}: {_pct(rows)} -> {_pct([rejudge(r) for r in rows])}")
    return out


def lists(results: dict) -> list[str]:
    out = ["## list: MS < MD over the placements of each list (stored -> judged again)"]
    for name, data in results.items():
        for model, m in data["models"].items():
            old, new = m["placements"], [rejudge(r) for r in m["placements"]]
            out.append(f"{name} / {model}: {_count(old)} -> {_count(new)}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", type=Path, help="an evaluation's results.json")
    args = ap.parse_args(argv)
    experiments = json.loads(args.results.read_text())["experiments"]
    lines: list[str] = []
    for name in ("single", "novel"):
        if name in experiments:
            lines += cases(name, experiments[name]["results"]) + [""]
    if "held_out" in experiments:
        lines += held_out(experiments["held_out"]["results"]) + [""]
    if "list" in experiments:
        lines += lists(experiments["list"]["results"]) + [""]
    if "rates" in experiments:
        lines += rates(experiments["rates"]["results"]) + [""]
    changed = same = 0
    for exp in experiments.values():
        for row in _rows(exp):
            new = rejudge(row)
            eq = all(  # the stored aims and positions are rounded to 0.1 mm
                a == b or (a is not None and b is not None and math.isclose(a, b, abs_tol=1e-3))
                for a, b in ((row["ms"], new["ms"]), (row["md"], new["md"]))
            )
            same, changed = same + eq, changed + (not eq)
    lines.append(f"placements whose MS / MD changed: {changed} of {changed + same}")
    print("\n".join(lines))
    return 0


def _rows(value: object) -> Iterable[dict]:
    """Every stored placement row under ``value``."""
    if isinstance(value, dict):
        if {"special_case", "ms", "md", "scene", "support"} <= set(value):
            yield value
            return
        for v in value.values():
            yield from _rows(v)
    elif isinstance(value, list):
        for v in value:
            yield from _rows(v)


if __name__ == "__main__":
    raise SystemExit(main())
