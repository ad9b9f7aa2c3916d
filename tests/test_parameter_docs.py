"""docs/cell.md's parameter tables are the nodes' own parameter tables (generated, checked here)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "write_parameter_docs.py"


def test_docs_cell_md_parameter_tables_match_the_nodes() -> None:
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--check"], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr + out.stdout


def test_a_changed_default_makes_the_check_fail(tmp_path: Path) -> None:
    """The check compares with the code: a doc with one default edited by hand is out of date."""
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        import write_parameter_docs as docs
    finally:
        sys.path.pop(0)
    text = docs.DOC.read_text()
    assert docs.render(text) == text
    edited = text.replace("| `retries` | `2` |", "| `retries` | `3` |")
    assert edited != text and docs.render(edited) == text
    from pack_cell.placement_loop import RETRIES

    assert f"| `retries` | `{RETRIES}` |" in text
