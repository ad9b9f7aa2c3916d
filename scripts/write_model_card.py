#!/usr/bin/env python3
"""Write the shipped checkpoints' model card from what the checkpoints and their runs record.

Every figure in the card is read from the checkpoints (config, data digest, training info) or
recomputed here (held-out metrics per item, with validate_affordance's code); nothing is typed in.
Also copies each run's training curves to docs/figures/.

    .venv/bin/python scripts/write_model_card.py [--train-out out/train] [--data data/variety]
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import statistics
from pathlib import Path

from bench_foundation import machine

from pack_affordance.cli.validate import validate
from pack_affordance.network.checkpoint import load_checkpoint, shipped_checkpoint
from pack_affordance.network.model import parameter_count
from pack_msgs_py.cloud_files import atomic_write

ROOT = Path(__file__).resolve().parents[1]
RUNS = {"developed": ("semantic", "developed.yaml"), "baseline": ("stability", "baseline.yaml")}
"""Both train on one simulated dataset: the developed model on its semantic labels, the baseline
relabelled by stability (train_affordance --labels stability)."""


def median_epoch_s(rows: list[dict]) -> float:
    """Median wall time of one epoch (training + validation), robust to epochs that shared the CPU."""
    ends = [0.0] + [float(r["wall_s"]) for r in rows]
    return statistics.median(b - a for a, b in zip(ends[:-1], ends[1:]))


def kernel_read_lines(info: dict) -> list[str]:
    """What scripts/set_kernel_lattice.py recorded: the read changed after training, same weights."""
    rec = info.get("kernel_lattice")
    if not rec:
        return []
    line = (
        f"The kernel reads the scene through a {100 * rec['spacing']:g} cm lattice, set after training "
        f"with the same weights (`scripts/set_kernel_lattice.py --spacing {rec['spacing']:g}`)"
    )
    val = rec.get("validation")
    if val:
        b, a = val["before"], val["after"]
        line += (
            f"; held-out scenes of `{val['dataset']}` with the read it was trained with and with the "
            f"lattice: AP {b['ap']:.4f} -> {a['ap']:.4f}, accuracy {b['accuracy']:.4f} -> {a['accuracy']:.4f}"
        )
    return ["", line + "."]


def section(name: str, train_out: Path, data: Path) -> str:
    path = shipped_checkpoint(name)
    model, info = load_checkpoint(path)
    cfg = model.config
    labels, config_file = RUNS[name]
    if cfg.factored:
        config_file = "factored.yaml"
    report = validate(str(data), name, progress=False)  # on the labels the checkpoint trained on
    o = report["overall"]
    log = train_out / name / "log.csv"
    rows = list(csv.DictReader(open(log))) if log.is_file() else []
    tc = info["train_config"]
    epochs = f"{tc['epochs']} epochs"
    if not rows:  # the run's folder is not here: say what the checkpoint alone tells
        epochs = f"up to {tc['epochs']} epochs (the run's log.csv is not in {train_out / name})"
    elif len(rows) < tc["epochs"]:
        epochs = f"{len(rows)} epochs (of {tc['epochs']}: stopped at the 60 min budget)"
    relabelled = ", relabelled by stability" if info["data"].get("relabelled") else ""
    parts = info["data"].get("parts", [info["data"]])
    folders = " ".join(p["dataset"] for p in parts)
    code = ", ".join(sorted({p["code_version"] for p in parts}))
    lines = [
        f"## {name}.pt",
        "",
        f"- Inputs: **{cfg.features}**; labels: **{info['data']['labels']}** "
        f"({'stable and plausible' if labels == 'semantic' else 'stable'}).",
        f"- {parameter_count(model):,} parameters, {path.stat().st_size / 2**20:.1f} MB.",
        f"- Data: `make data` ({folders}{relabelled}, manifest sha256 "
        f"`{info['data']['manifest_sha256'][:16]}...`, "
        f"generator code `{code}`); {info['train_scenes']} training scenes "
        f"({info['train_trials']} trials, {100 * info['positive_rate']:.1f} % positive), "
        f"{info['val_scenes']} held-out scenes ({info['val_trials']} trials).",
        f"- Training: `train_affordance {folders}{' --labels stability' if labels == 'stability' else ''} "
        f"--config packages/pack_affordance/config/{config_file} "
        f"--out out/train/{name}`: {epochs} of {tc['batch_scenes']} scenes per step, Adam "
        f"lr {tc['lr']} x {tc['lr_decay']} per epoch, positive weight {info['pos_weight']:.2f} "
        f"({tc['class_balance']} of the negative/positive ratio), augmentation "
        f"{'on' if tc['augment']['enabled'] else 'off'}"
        + (
            f", auxiliary semantic heads (weight {tc.get('semantic_weight', 1.0)}; training only)"
            if cfg.semantic_aux
            else ""
        )
        + f"; best epoch {info['epoch']}.",
        f"- Wall time: {info['wall_s'] / 60:.1f} min to the best epoch"
        + (f", {float(rows[-1]['wall_s']) / 60:.1f} min for all {len(rows)} epochs" if rows else "")
        + f" ({machine()})"
        + (f"; median epoch {median_epoch_s(rows):.0f} s." if rows else "."),
        "",
        f"Held-out scenes of `{data}` (threshold 0.5): accuracy {o['accuracy']:.3f}, "
        f"precision {o['precision']:.3f}, "
        f"recall {o['recall']:.3f}, **F1 {o['f1']:.3f}, AP {o['ap']:.3f}** "
        f"(best F1 over thresholds {o['best_f1']:.3f} at {o['best_threshold']:.2f}).",
    ]
    lines += kernel_read_lines(info)
    t = report["overall_at_threshold"]
    if t is not None:
        lines += [
            "",
            f"At the operating threshold {report['threshold']:.3f}, fitted on the training scenes (the "
            f"F1-optimal threshold there; held-out scenes do not choose it): precision {t['precision']:.3f}, "
            f"recall {t['recall']:.3f}, **F1 {t['f1']:.3f}**.",
        ]
    lines += [
        "",
        "| acting family (variants together) | trials | positive % | F1 at 0.5 | F1 at the operating "
        "threshold | AP |",
        "|---|---|---|---|---|---|",
    ]
    for item, m in report["per_item"].items():
        rate = 100 * m["positive_rate"]
        f1t = m.get("f1_at_threshold", float("nan"))
        lines.append(f"| {item} | {m['count']} | {rate:.1f} | {m['f1']:.3f} | {f1t:.3f} | {m['ap']:.3f} |")
    decide = 0.5 if report["threshold"] is None else report["threshold"]
    lines += [
        "",
        f"By the clause of the plausibility rule that judged each trial (at threshold {decide:.3f}):",
        "",
        "| clause | trials | positives | true positives | false positives | false negatives |",
        "|---|---|---|---|---|---|",
    ]
    for clause, c in report["per_clause"].items():
        lines.append(
            f"| {clause} | {c['count']} | {c['positives']} | {c['true_positives']} | "
            f"{c['false_positives']} | {c['false_negatives']} |"
        )
    if (train_out / name / "curves.png").is_file():
        shutil.copy(train_out / name / "curves.png", ROOT / "docs/figures" / f"training_{name}.png")
        lines += ["", f"![training curves of {name}](../../../../docs/figures/training_{name}.png)"]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--train-out", default="out/train")
    parser.add_argument("--data", default="data/variety")
    args = parser.parse_args()
    head = (ROOT / "docs/model_card_head.md").read_text()
    body = "\n".join(section(n, Path(args.train_out), Path(args.data)) for n in RUNS)
    card = head.rstrip() + "\n\n" + body
    out = shipped_checkpoint("developed").parent / "MODEL_CARD.md"
    atomic_write(out, lambda tmp: tmp.write_text(card))
    print(card)
    print(json.dumps({"written": str(out)}))


if __name__ == "__main__":
    main()
