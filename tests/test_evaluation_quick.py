"""`evaluate_affordance all --quick`: the whole suite on small samples, as CI runs it.

Checks the report's structure, that every figure it links exists, that no placeholder or NaN
slipped into it, and that its numbers are computed: MS/MD are recomputed from the raw positions
stored in results.json, and the rates from the stored placements.
"""

from __future__ import annotations

import json
import math
import re
from collections import Counter
from pathlib import Path

import pytest

from pack_cell.evaluation.cli import main
from pack_sim.plausibility import FLOOR_FAILURES


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The quick run, with a user recording (a ROS 2 bag written by record_sim_bag) for 'real'."""
    from pack_perception.cli.record_sim_bag import main as record

    work = tmp_path_factory.mktemp("eval")
    bag = work / "user_bag"
    assert record(["--items", "cracker_box,apple", "--frames", "1", "--seed", "5", "--out", str(bag)]) == 0
    out = work / "report"
    assert main(["all", "--quick", "--out", str(out), "--threads", "2", "--recording", f"{bag}:orange"]) == 0
    return out


def test_report_has_every_experiment_and_its_figures(report: Path) -> None:
    md = (report / "report.md").read_text()
    for heading in (
        "## Findings",
        "## Single known items",
        "## Novel items",
        "## Recorded scenes",
        "## Packing lists",
        "## Success rates",
        "## Held-out families and recoloured items",
        "## Whole orders from an empty box",
    ):
        assert heading in md, heading
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(links) >= 8
    for link in links:
        assert (report / link).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", link
    assert list((report / "recordings").glob("*.bag")), "the real experiment records its scenes"
    assert "| user_bag: orange | developed | user recording |" in md


def test_report_has_no_placeholders(report: Path) -> None:
    md = (report / "report.md").read_text()
    for bad in ("nan", "None", "TODO", "XXX", "{", "}", "inf"):
        assert not re.search(rf"(?<![A-Za-z_]){re.escape(bad)}(?![A-Za-z_])", md), bad
    rows = [ln for ln in md.splitlines() if ln.startswith("| ") and not ln.startswith("| model |")]
    assert rows and all(ln.count("|") >= 3 for ln in rows)


def _numbers(value: object) -> list[float]:
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    if isinstance(value, list):
        return [x for v in value for x in _numbers(v)]
    return [float(value)] if isinstance(value, (int, float)) and not isinstance(value, bool) else []


def test_results_are_finite_and_recomputable(report: Path) -> None:
    data = json.loads((report / "results.json").read_text())
    assert set(data["experiments"]) == {"single", "novel", "held_out", "real", "list", "rates", "orders"}
    assert all(math.isfinite(x) for x in _numbers(data))
    rows = [
        row
        for case in data["experiments"]["single"]["results"].values()
        for m in case["models"].values()
        for row in m["placements"]
    ]
    rows += [
        row
        for by_placer in data["experiments"]["rates"]["results"]["placements"].values()
        for placements in by_placer.values()
        for row in placements
    ]
    rows += [
        row
        for runs in data["experiments"]["orders"]["results"]["runs"].values()
        for run in runs
        for row in run["rows"]
    ]
    assert len(rows) > 40
    for row in rows:
        # Eq. 3.1-3.2 by hand, with thesis 3.3's special case where a soft item rests on a hard
        # stackable item (hard stackable items count as its class there); on the floor the strict
        # classes the rule judges by. A row keeps only the main support: it may rest on more.
        support = row["support"].rsplit("#", 1)[0]
        on_one = any(s["name"] == support and s["hard"] and s["stackable"] for s in row["scene"])
        if not row["hard"] and on_one:
            assert row["special_case"]
        if row["hard"] or row["clause"] in ("corner", "near_same", "far_from_other"):
            assert not row["special_case"]
        special = row["special_case"]
        same = [s for s in row["scene"] if s["hard"] == row["hard"] or (special and s["stackable"])]
        other = [s for s in row["scene"] if s not in same]
        for got, group in ((row["ms"], same), (row["md"], other)):
            want = min(
                (math.hypot(row["x"] - s["position"][0], row["y"] - s["position"][1]) for s in group),
                default=None,
            )
            assert (got is None and want is None) or got == pytest.approx(want, abs=1e-3)


def test_rates_follow_from_the_stored_placements(report: Path) -> None:
    rates = json.loads((report / "results.json").read_text())["experiments"]["rates"]["results"]
    assert set(rates["rates"]) == {"in_distribution", "held_out", "recoloured"}
    for name, by_placer in rates["placements"].items():
        assert set(by_placer) == {
            "developed",
            "baseline",
            "developed+twin",
            "developed+twin/network",
            "proposals+twin",
            "random_stable",
            "oracle",
        }
        for placer, placements in by_placer.items():
            assert len(placements) == 8 and {p["set"] for p in placements} == {name}
            stable = rates["rates"][name][placer]["stable"]
            assert stable["k"] == sum(p["stable"] for p in placements) and stable["n"] == 8
            assert stable["low"] <= stable["rate"] <= stable["high"]
            both = rates["rates"][name][placer]["stable_and_plausible"]["k"]
            assert both == sum(p["stable"] and p["plausible"] for p in placements)
            assert not any(p["plausible"] and not p["stable"] for p in placements)  # the tightened rule
        solved = [i for i, p in enumerate(by_placer["oracle"]) if p["stable"] and p["plausible"]]
        for placer, placements in by_placer.items():  # the rate over the scenes the oracle solves
            feasible = rates["rates"][name][placer]["feasible"]
            assert feasible["n"] == len(solved)
            good = [p["stable"] and p["plausible"] for p in placements]
            assert feasible["k"] == sum(good[i] for i in solved)
        assert rates["rates"][name]["oracle"]["feasible"]["k"] == len(solved)
    for name, by_model in rates["floor_failures"].items():  # why the floor clauses failed
        for model, counts in by_model.items():
            failed = [p for p in rates["placements"][name][model] if not (p["stable"] and p["plausible"])]
            coded = Counter(f"{p['clause']}/{p['failure']}" for p in failed if p["failure"])
            assert counts == dict(coded)
            assert all(p["failure"] in FLOOR_FAILURES for p in failed if p["failure"])
    held = {p["item"] for p in rates["placements"]["held_out"]["developed"]}
    assert all("~" in item for item in held)  # variants only: families and looks training never saw
    recoloured = {p["item"] for p in rates["placements"]["recoloured"]["oracle"]}
    assert all("~solid_" in item for item in recoloured)


def test_whole_orders_count_from_their_runs(report: Path) -> None:
    orders = json.loads((report / "results.json").read_text())["experiments"]["orders"]["results"]
    assert set(orders["runs"]) == {
        "developed",
        "developed+retries",
        "baseline",
        "baseline+retries",
        "developed+twin",
        "developed+twin/network",
        "proposals+twin",
        "oracle",
    }
    feasible = orders["feasible"]
    assert feasible == [run["completed"] for run in orders["runs"]["oracle"]]
    for placer, runs in orders["runs"].items():
        s = orders["summary"][placer]
        assert s["completed"]["k"] == sum(r["completed"] for r in runs)
        assert s["completed_of_feasible"]["n"] == sum(feasible)
        for run in runs:
            ok = [row["stable"] and row["plausible"] for row in run["rows"]]
            assert run["success"] == ok and run["before_failure"] == (ok + [False]).index(False)
            assert run["first_in_corner"] == (ok[0] and run["rows"][0]["clause"] == "corner")
            if run["first_in_corner"]:  # the rule's corner: both wall gaps within its tolerance
                assert run["first_wall_gap"] <= 0.03
        gaps = [r["first_wall_gap"] for r in runs if r["first_wall_gap"] is not None]
        assert s["first_wall_gap"]["gaps"] == gaps and s["first_wall_gap"]["within"] == sum(
            g <= 0.03 for g in gaps
        )
    assert len(orders["thesis_order"]["developed"]["success"]) == 7
    assert (report / "figures" / "first_item_wall_gap.png").stat().st_size > 0


def test_a_rerun_resumes_from_the_journal(report: Path, tmp_path: Path) -> None:
    """Every rates scene and order is journalled as it lands: the same command into the same folder
    after a kill (its last line cut off) recomputes only what is missing, with the same results."""
    first = json.loads((report / "results.json").read_text())["experiments"]
    lines = (report / "journal.jsonl").read_text().splitlines()
    assert len(lines) == 3 * 8 * 7 + 8 * (2 + 1)  # 8 scenes a set, a row per placer; orders per placer
    out = tmp_path / "again"
    out.mkdir()
    (out / "journal.jsonl").write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2])
    assert main(["rates", "orders", "--quick", "--out", str(out), "--threads", "2"]) == 0
    again = json.loads((out / "results.json").read_text())
    assert again["meta"]["journal_rows_reused"] == len(lines) - 1 and again["meta"]["pending"] == []
    for name in ("rates", "orders"):
        assert again["experiments"][name]["results"] == first[name]["results"], name
    assert "earlier, interrupted run" in (out / "report.md").read_text()


def test_a_new_developed_checkpoint_reruns_only_its_own_rows(report: Path, tmp_path: Path) -> None:
    """Rows are journalled per placer, a model's tagged by its checkpoint's bytes: evaluating another
    developed checkpoint (here the baseline's, copied) into the same folder reuses the baseline,
    random and oracle rows and places only with the new model, whose rows are then the baseline's."""
    import shutil

    from pack_affordance.network.checkpoint import resolve_checkpoint

    first = json.loads((report / "results.json").read_text())["experiments"]
    lines = (report / "journal.jsonl").read_text().splitlines()
    model = tmp_path / "another_developed.pt"
    shutil.copy(resolve_checkpoint("baseline"), model)
    out = tmp_path / "again"
    out.mkdir()
    (out / "journal.jsonl").write_text("\n".join(lines) + "\n")
    assert (
        main(["rates", "orders", "--quick", "--out", str(out), "--threads", "2", "--developed", str(model)])
        == 0
    )
    again = json.loads((out / "results.json").read_text())
    # its rates scenes alone and with the twin (both orders of checks); its orders and the thesis
    # order: alone, with retries and with the twin twice (uniform proposals use no model: reused)
    own = 3 * 3 * 8 + 4 * (2 + 1)
    assert again["meta"]["journal_rows_reused"] == len(lines) - own

    def unnamed(row: dict) -> dict:
        return {k: v for k, v in row.items() if k != "placer"}

    placed = again["experiments"]["rates"]["results"]["placements"]
    for name, by_placer in first["rates"]["results"]["placements"].items():
        for placer in ("baseline", "random_stable", "oracle"):
            assert placed[name][placer] == by_placer[placer], (name, placer)
        assert [unnamed(r) for r in placed[name]["developed"]] == [unnamed(r) for r in by_placer["baseline"]]
    runs = again["experiments"]["orders"]["results"]["runs"]
    assert runs["oracle"] == first["orders"]["results"]["runs"]["oracle"]
    for a, b in zip(runs["developed+retries"], first["orders"]["results"]["runs"]["baseline+retries"]):
        assert [unnamed(r) for r in a["rows"]] == [unnamed(r) for r in b["rows"]]
