"""Dataset statistics: per-item and per-label counts, and a PNG a person can check at a glance."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from pack_msgs_py.box import DEFAULT_BOX
from pack_sim.assets.catalogue import family_of
from pack_sim.datagen.dataset import DatasetReader
from pack_sim.topview import draw_box_outline, new_figure, save_figure


def support_kind(support: str) -> str:
    return support if support in ("floor", "wall", "ground", "none") else "item"


def dataset_stats(reader: DatasetReader) -> dict:
    """Counts over all shards: per acting item family (variants together), per outcome combination,
    per rule clause (and its positives), per support, per drop proposal kind, per scene kind."""
    per_item: dict[str, Counter] = defaultdict(Counter)
    combos: Counter = Counter()
    clauses: Counter = Counter()
    supports: Counter = Counter()
    proposals: dict[str, Counter] = defaultdict(Counter)
    clause_positives: Counter = Counter()
    scene_kinds: Counter = Counter()
    scenes = 0
    scene_sizes: Counter = Counter()
    for arrays in reader:
        scenes += len(arrays["scene_index"])
        for items_json in arrays["scene_items"]:
            scene_sizes[items_json.count('"instance"')] += 1
        scene_kinds.update(str(k) for k in arrays.get("scene_kind", ["rule"] * len(arrays["scene_index"])))
        acting = arrays["acting"][arrays["trial_scene"]]
        aimed = arrays.get("proposal", np.full(len(acting), "uniform"))
        for name, stable, plausible, label, clause, support, proposal in zip(
            acting,
            arrays["stable"],
            arrays["plausible"],
            arrays["label"],
            arrays["clause"],
            arrays["support"],
            aimed,
        ):
            proposals[str(proposal)]["trials"] += 1
            proposals[str(proposal)]["positives"] += int(label)
            clause_positives[str(clause)] += int(label)
            c = per_item[family_of(str(name))]
            c["trials"] += 1
            c["positives"] += int(label)
            c["stable"] += int(stable)
            c["plausible"] += int(plausible)
            combos[("stable" if stable else "unstable", "plausible" if plausible else "implausible")] += 1
            clauses[(str(clause), bool(plausible))] += 1
            supports[support_kind(str(support))] += 1
    trials = sum(c["trials"] for c in per_item.values())
    positives = sum(c["positives"] for c in per_item.values())
    return {
        "labels": reader.config.labels,
        "scenes": scenes,
        "trials": trials,
        "positives": positives,
        "positive_rate": positives / trials if trials else 0.0,
        "scene_item_counts": dict(sorted(scene_sizes.items())),
        "per_item": {
            k: dict(v) | {"positive_rate": v["positives"] / v["trials"]} for k, v in sorted(per_item.items())
        },
        "outcomes": {f"{a} & {b}": n for (a, b), n in sorted(combos.items())},
        "clauses": {
            f"{c} ({'plausible' if p else 'implausible'})": n for (c, p), n in sorted(clauses.items())
        },
        "supports": dict(supports),
        "clause_positives": dict(sorted(clause_positives.items())),
        "proposals": {k: dict(v) for k, v in sorted(proposals.items())},
        "scene_kinds": dict(sorted(scene_kinds.items())),
    }


def format_stats(stats: dict) -> str:
    lines = [
        f"labels: {stats['labels']}   scenes: {stats['scenes']}   trials: {stats['trials']}   "
        f"positives: {stats['positives']} ({stats['positive_rate']:.1%})",
        f"scene item counts: {stats['scene_item_counts']}",
        "",
        f"{'acting family':18s} {'trials':>7s} {'pos':>6s} {'stable':>7s} {'plaus.':>7s} {'pos rate':>9s}",
    ]
    for name, c in stats["per_item"].items():
        lines.append(
            f"{name:18s} {c['trials']:7d} {c['positives']:6d} {c['stable']:7d} {c['plausible']:7d} "
            f"{c['positive_rate']:9.1%}"
        )
    lines += ["", "outcomes:"] + [f"  {k:28s} {v}" for k, v in stats["outcomes"].items()]
    lines += ["rule clauses:"] + [f"  {k:28s} {v}" for k, v in stats["clauses"].items()]
    lines += ["rests on:"] + [f"  {k:28s} {v}" for k, v in sorted(stats["supports"].items())]
    lines += ["positives per clause:"] + [f"  {k:28s} {v}" for k, v in stats["clause_positives"].items()]
    lines += ["drops aimed by:"] + [
        f"  {k:28s} {v['trials']} trials, {v['positives']} positive" for k, v in stats["proposals"].items()
    ]
    lines += [f"scene kinds: {stats['scene_kinds']}"]
    return "\n".join(lines)


def example_scene_index(arrays: dict[str, np.ndarray]) -> int:
    """The shard scene with the most items that has both labels among its trials (else scene 0)."""
    best, best_key = 0, (-1, -1)
    for k in range(len(arrays["scene_index"])):
        labels = arrays["label"][arrays["trial_scene"] == k]
        key = (int(labels.any() and not labels.all()), arrays["scene_items"][k].count('"instance"'))
        if key > best_key:
            best, best_key = k, key
    return best


def save_stats_png(path: str | Path, reader: DatasetReader, stats: dict) -> Path:
    fig, axes = new_figure(1, 3, figsize=(17, 5.2), gridspec_kw={"width_ratios": [1, 1.6, 1.2]})
    ax_bal, ax_items, ax_scene = axes
    outcomes = stats["outcomes"]
    ax_bal.bar(
        range(len(outcomes)),
        list(outcomes.values()),
        color=[
            "tab:red" if "unstable" in k else ("tab:green" if "& plausible" in k else "tab:orange")
            for k in outcomes
        ],
    )
    ax_bal.set_xticks(range(len(outcomes)), [k.replace(" & ", "\n") for k in outcomes], fontsize=8)
    ax_bal.set_title(f"class balance ({stats['labels']} labels: {stats['positive_rate']:.1%} positive)")
    ax_bal.set_ylabel("trials")

    names = list(stats["per_item"])
    rates = [stats["per_item"][n]["positive_rate"] for n in names]
    stable = [stats["per_item"][n]["stable"] / stats["per_item"][n]["trials"] for n in names]
    x = np.arange(len(names))
    ax_items.bar(x - 0.2, rates, 0.4, label="positive (label)", color="tab:green")
    ax_items.bar(x + 0.2, stable, 0.4, label="stable", color="tab:gray")
    ax_items.set_xticks(x, names, rotation=50, ha="right", fontsize=8)
    ax_items.set_ylim(0, 1)
    ax_items.set_title("rate per acting item")
    ax_items.legend(fontsize=8)

    arrays = reader.load_shard(reader.shard_indices[0])
    k = example_scene_index(arrays)
    xyz, rgb = arrays["scene_xyz"][k], arrays["scene_rgb"][k]
    order = np.argsort(xyz[:, 2])
    ax_scene.scatter(
        xyz[order, 0], xyz[order, 1], c=rgb[order] / 255.0, s=3, marker="s", linewidths=0, alpha=0.6
    )
    sel = arrays["trial_scene"] == k
    t_xyz, t_label = arrays["trial_xyz"][sel], arrays["label"][sel]
    ax_scene.scatter(
        t_xyz[t_label, 0],
        t_xyz[t_label, 1],
        marker="o",
        s=60,
        facecolors="none",
        edgecolors="lime",
        linewidths=2,
        label="positive trial",
    )
    ax_scene.scatter(
        t_xyz[~t_label, 0], t_xyz[~t_label, 1], marker="x", s=50, c="red", label="negative trial"
    )
    draw_box_outline(ax_scene, DEFAULT_BOX)
    ax_scene.set_aspect("equal")
    ax_scene.set_title(
        f"scene {int(arrays['scene_index'][k])}: acting item {arrays['acting'][k]}", fontsize=10
    )
    ax_scene.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path)
