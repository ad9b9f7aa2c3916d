"""The report folder: report.md (every table, finding and figure), results.json (all numbers)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

from pack_cell.evaluation.experiments import Section
from pack_msgs_py.cloud_files import atomic_write


def _cell(value: object) -> str:
    return str(value).replace("|", "/")


def markdown(sections: Sequence[Section], meta: dict) -> str:
    lines = [
        "# Evaluation report",
        "",
        f"Command: `{meta['command']}`  ",
        f"Machine: {meta['machine']}; wall time {meta['seconds']:.0f} s; seed {meta['seed']}"
        f"{'; QUICK mode (small samples, for CI)' if meta['quick'] else ''}.  ",
        f"Models: {', '.join(f'{k} ({v})' for k, v in meta['checkpoints'].items())}.",
        "",
        "Rows labelled 'thesis' quote the thesis's own reported figures (chapter 3) for comparison; "
        "every other number was computed by this run"
        + (
            f" (of it, {meta['journal_rows_reused']} rates scenes and orders by an earlier, interrupted run "
            "of the same command, setup, checkpoints and code: journal.jsonl)."
            if meta.get("journal_rows_reused")
            else "."
        ),
        "",
    ]
    if meta.get("pending"):
        lines += [f"**Incomplete**: still running or not run: {', '.join(meta['pending'])}.", ""]
    findings = [f for s in sections for f in s.findings]
    if findings:
        lines += ["## Findings", ""] + [f"- {f}" for f in findings] + [""]
    for s in sections:
        lines += [f"## {s.title}", "", s.intro, ""]
        for t in s.tables:
            lines += [f"### {t.title}", ""]
            if t.note:
                lines += [t.note, ""]
            lines.append("| " + " | ".join(t.header) + " |")
            lines.append("|" + "---|" * len(t.header))
            lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in t.rows]
            lines.append("")
        lines += [f"![{Path(f).stem}]({f})" for f in s.figures] + [""]
    return "\n".join(lines)


def _clean(value: object) -> object:
    """JSON-safe: NaN/inf -> None, tuples -> lists, numpy scalars -> Python."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()  # numpy scalar
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_report(out: Path, sections: Sequence[Section], meta: dict) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    data = {
        "meta": meta,
        "experiments": {
            s.name: {"title": s.title, "results": s.results, "findings": s.findings, "figures": s.figures}
            for s in sections
        },
    }
    text = json.dumps(_clean(data), indent=1, allow_nan=False)
    atomic_write(out / "results.json", lambda tmp: tmp.write_text(text + "\n"))
    md = markdown(sections, meta)
    return atomic_write(out / "report.md", lambda tmp: tmp.write_text(md))
