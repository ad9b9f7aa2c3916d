"""evaluate_affordance items: a user's own items (a catalogue file's) evaluated the way held_out
evaluates the held-out families, into the same report."""

from __future__ import annotations

import json
from pathlib import Path

import trimesh

from pack_cell.evaluation.cli import main


def _catalogue(root: Path) -> Path:
    """One item of your own from a mesh file: a 12 x 8 x 5 cm soft box (a pastry box)."""
    trimesh.creation.box((0.12, 0.08, 0.05)).export(root / "pastry_box.obj")
    path = root / "catalogue.yaml"
    path.write_text("items:\n  pastry_box: {mesh: pastry_box.obj, hard: false, stackable: true, mass: 0.2}\n")
    return path


def test_your_items_are_evaluated_as_the_held_out_ones(tmp_path: Path) -> None:
    out = tmp_path / "eval"
    catalogue = _catalogue(tmp_path)
    assert main(["items", "--quick", "--out", str(out), "--threads", "1", "--catalogue", str(catalogue)]) == 0
    results = json.loads((out / "results.json").read_text())["experiments"]["items"]["results"]
    assert list(results) == ["pastry_box"] and results["pastry_box"]["kind"] == "your item"
    for model in ("developed", "baseline"):
        r = results["pastry_box"]["models"][model]
        assert r["n"] == 2 and len(r["placements"]) == 2 and 0 <= r["success"] <= 2
        assert all(p["item"] == "pastry_box" for p in r["placements"])
    md = (out / "report.md").read_text()
    assert "| pastry_box (your item) | developed |" in md
    assert (out / "figures" / "items_00.png").read_bytes()[:4] == b"\x89PNG"


def test_items_without_a_catalogue_file_says_so(tmp_path: Path, capsys) -> None:
    assert main(["items", "--quick", "--out", str(tmp_path)]) == 2
    assert "items needs --catalogue FILE" in capsys.readouterr().err
