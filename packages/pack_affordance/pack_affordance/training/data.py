"""Interaction data in memory, split by scene, and assembled into network-ready batches.

A batch is a few scenes with all their trials: one scene backbone pass and one item backbone pass
per scene serve its K trials. The scene backbone sees `scene_points` of the cloud, always
including the trials' query points; the item backbone sees `item_points` of the item's complete
cloud, turned by a random yaw so its features do not depend on how the item cloud is oriented (the
trial yaw is applied to the kernel instead).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from pack_affordance.inference.box_fit import quarter_turn
from pack_affordance.network.model import ModelConfig, input_features
from pack_affordance.network.semantic_aux import point_classes
from pack_affordance.training.augment import AugmentConfig, colour_jitter, depth_noise, kept_points
from pack_affordance.training.rule_targets import RuleScene, pick_rule_points, rule_scenes_of, rule_targets
from pack_sim.datagen.dataset import MANIFEST, DatasetReader
from pack_sim.labels import relabel_shard

VALIDATION_EVERY = 10  # every 10th shard is held out: whole scenes the model never trains on


@dataclass
class TrialSet:
    """Scenes, their acting items' clouds and the trials of a dataset (or a subset of its scenes)."""

    scene_xyz: np.ndarray  # (S, N, 3) float32
    scene_rgb: np.ndarray  # (S, N, 3) uint8
    scene_item: np.ndarray  # (S,) index into item_names
    item_names: list[str]
    item_xyz: np.ndarray  # (I, M, 3)
    item_rgb: np.ndarray  # (I, M, 3)
    trial_scene: np.ndarray  # (T,) index into scenes
    trial_point: np.ndarray  # (T,) index into the scene's points
    trial_xyz: np.ndarray  # (T, 3)
    trial_yaw: np.ndarray  # (T,)
    label: np.ndarray  # (T,) bool
    clause: np.ndarray  # (T,) str: which clause of the plausibility rule judged the trial
    stable: np.ndarray | None = None  # (T,) bool: the item stayed where it was put
    plausible: np.ndarray | None = None  # (T,) bool: the rule accepts where it came to rest
    rule_scenes: list[RuleScene] | None = None  # (S,): what the rule needs (dense targets)
    scene_class: np.ndarray | None = None  # (S, N) int8: each scene point's class (semantic_aux)

    @property
    def num_scenes(self) -> int:
        return len(self.scene_xyz)

    @property
    def positive_rate(self) -> float:
        return float(self.label.mean()) if len(self.label) else 0.0

    def trials_of(self, scene: int) -> np.ndarray:
        return self._by_scene[scene]

    def __post_init__(self) -> None:
        order = np.argsort(self.trial_scene, kind="stable")
        bounds = np.searchsorted(self.trial_scene[order], np.arange(self.num_scenes + 1))
        self._by_scene = [order[bounds[s] : bounds[s + 1]] for s in range(self.num_scenes)]

    def subset(self, scenes: np.ndarray) -> TrialSet:
        scenes = np.asarray(scenes, dtype=np.int64)
        new_index = np.full(self.num_scenes, -1)
        new_index[scenes] = np.arange(len(scenes))
        t = np.concatenate([self.trials_of(s) for s in scenes]) if len(scenes) else np.zeros(0, np.int64)
        return TrialSet(
            self.scene_xyz[scenes],
            self.scene_rgb[scenes],
            self.scene_item[scenes],
            self.item_names,
            self.item_xyz,
            self.item_rgb,
            new_index[self.trial_scene[t]],
            self.trial_point[t],
            self.trial_xyz[t],
            self.trial_yaw[t],
            self.label[t],
            self.clause[t],
            None if self.stable is None else self.stable[t],
            None if self.plausible is None else self.plausible[t],
            None if self.rule_scenes is None else [self.rule_scenes[k] for k in scenes],
            None if self.scene_class is None else self.scene_class[scenes],
        )


def manifest_digest(folder: str | Path) -> str:
    """sha256 of the dataset's manifest: names exactly the data a checkpoint was trained on."""
    return hashlib.sha256((Path(folder) / MANIFEST).read_bytes()).hexdigest()


def load_dataset(
    folder: str | Path, shards: list[int] | None = None, progress: bool = True, labels: str | None = None
) -> tuple[TrialSet, np.ndarray]:
    """Load (some) shards into one TrialSet; also returns each scene's shard index.

    ``labels`` ('semantic' or 'stability'): recompute every trial's label from its raw outcome
    with today's rule (pack_sim.labels.relabel_shard), so one simulated dataset trains both models
    and a changed rule needs no new simulation; None keeps the labels stored in the shards."""
    reader = DatasetReader(folder)
    indices = reader.shard_indices if shards is None else shards
    parts, scene_shard = [], []
    for i in tqdm(indices, desc=f"loading {Path(folder).name}", unit="shard", disable=not progress):
        a = reader.load_shard(i)
        if labels is not None:
            a = relabel_shard(a, labels)
        parts.append(shard_trial_set(a))
        scene_shard.append(np.full(len(a["scene_index"]), i))
    return concat_trial_sets(parts), np.concatenate(scene_shard)


def shard_trial_set(a: dict[str, np.ndarray]) -> TrialSet:
    """One shard's arrays as a TrialSet."""
    names = [str(n) for n in a["item_names"]]
    rules = rule_scenes_of(a)
    return TrialSet(
        a["scene_xyz"],
        a["scene_rgb"],
        np.array([names.index(str(n)) for n in a["acting"]], dtype=np.int64),
        names,
        a["item_xyz"],
        a["item_rgb"],
        a["trial_scene"],
        a["trial_point"].astype(np.int64),
        a["trial_xyz"],
        a["trial_yaw"],
        a["label"],
        a["clause"],
        a["stable"],
        a["plausible"],
        rules,
        np.stack([point_classes(i, [it.hard for it in r.items]) for i, r in zip(a["scene_instance"], rules)]),
    )


def concat_trial_sets(parts: Sequence[TrialSet]) -> TrialSet:
    """Several TrialSets as one: scenes and trials in order, items merged by name (the first
    dataset's cloud of a name is kept, as load_dataset does across shards)."""
    if not parts:
        raise ValueError("no trial sets to concatenate")
    names: list[str] = []
    item_xyz, item_rgb = [], []
    remap = []
    for part in parts:
        for k, name in enumerate(part.item_names):
            if name not in names:
                names.append(name)
                item_xyz.append(part.item_xyz[k])
                item_rgb.append(part.item_rgb[k])
        remap.append(np.array([names.index(n) for n in part.item_names], dtype=np.int64))
    offsets = np.cumsum([0] + [p.num_scenes for p in parts])
    return TrialSet(
        np.concatenate([p.scene_xyz for p in parts]),
        np.concatenate([p.scene_rgb for p in parts]),
        np.concatenate([r[p.scene_item] for p, r in zip(parts, remap)]),
        names,
        np.stack(item_xyz),
        np.stack(item_rgb),
        np.concatenate([p.trial_scene + off for p, off in zip(parts, offsets)]),
        np.concatenate([p.trial_point for p in parts]),
        np.concatenate([p.trial_xyz for p in parts]),
        np.concatenate([p.trial_yaw for p in parts]),
        np.concatenate([p.label for p in parts]),
        np.concatenate([p.clause for p in parts]),
        *(
            None
            if any(getattr(p, name) is None for p in parts)
            else np.concatenate([getattr(p, name) for p in parts])
            for name in ("stable", "plausible")
        ),
        None if any(p.rule_scenes is None for p in parts) else [r for p in parts for r in p.rule_scenes],
        None if any(p.scene_class is None for p in parts) else np.concatenate([p.scene_class for p in parts]),
    )


def load_datasets(
    folders: Sequence[str | Path],
    shards: Sequence[list[int] | None] | None = None,
    progress: bool = True,
    labels: str | None = None,
) -> tuple[TrialSet, np.ndarray]:
    """Several datasets (yours next to the shipped recipe's, a second round of data) as one
    TrialSet, with each scene's shard index in its own dataset, so split_scenes holds out every
    VALIDATION_EVERY-th shard of each. ``shards``: per folder, the shards to load (None: all)."""
    shards = [None] * len(folders) if shards is None else list(shards)
    if len(shards) != len(folders):
        raise ValueError(f"{len(folders)} datasets but {len(shards)} shard lists")
    loaded = [load_dataset(f, s, progress, labels) for f, s in zip(folders, shards) if s is None or len(s)]
    if not loaded:
        raise ValueError("no shards to load")
    return concat_trial_sets([d for d, _ in loaded]), np.concatenate([sh for _, sh in loaded])


def split_scenes(scene_shard: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(train, validation) scene indices; validation holds every VALIDATION_EVERY-th shard."""
    val = scene_shard % VALIDATION_EVERY == VALIDATION_EVERY - 1
    return np.flatnonzero(~val), np.flatnonzero(val)


@dataclass
class Batch:
    scene_xyz: torch.Tensor  # (B, P, 3)
    scene_feats: torch.Tensor  # (B, P, C)
    item_xyz: torch.Tensor  # (B, Mi, 3)
    item_feats: torch.Tensor
    query_xyz: torch.Tensor  # (B, K, 3)
    query_feats: torch.Tensor
    yaw: torch.Tensor  # (B, K) kernel yaw relative to the item cloud given to the backbone
    label: torch.Tensor  # (B, K) float
    mask: torch.Tensor  # (B, K) bool: real trials (scenes with fewer trials are padded)
    # For a factored model: each trial's stability and plausibility (float, (B, K)), and the rule
    # points (B, R): scene points with the rule's verdict at the item's expected rest there.
    stable: torch.Tensor | None = None
    plausible: torch.Tensor | None = None
    rule_xyz: torch.Tensor | None = None  # (B, R, 3)
    rule_feats: torch.Tensor | None = None
    rule_yaw: torch.Tensor | None = None
    rule_label: torch.Tensor | None = None
    # For a model with semantic_aux: the class of each backbone input point (B, P) int64 and the
    # acting item's labels (B, 2) float: hard, stackable.
    scene_class: torch.Tensor | None = None
    acting_labels: torch.Tensor | None = None

    def to(self, device: torch.device) -> Batch:
        return Batch(
            **{
                k: None if getattr(self, k) is None else getattr(self, k).to(device)
                for k in self.__dataclass_fields__
            }
        )


def choose(rng: np.random.Generator, pool: np.ndarray, k: int) -> np.ndarray:
    """k entries of pool, without replacement when there are enough."""
    return rng.choice(pool, size=k, replace=len(pool) < k)


def make_batch(
    data: TrialSet,
    scenes: np.ndarray,
    model: ModelConfig,
    augment: AugmentConfig | None,
    rng: np.random.Generator,
    rule_points: int = 0,
    semantic: bool = False,
) -> Batch:
    """Assemble scenes (and all their trials) into tensors, augmenting when `augment` is enabled;
    with ``rule_points``, also that many scene points per scene with the rule's verdict there
    (``pack_affordance.training.rule_targets``; needs a TrialSet with stability and rule scenes); with
    ``semantic``, the targets of pack_affordance.network.semantic_aux (needs classes and rule scenes)."""
    aug = augment if augment is not None and augment.enabled else None
    k = max(len(data.trials_of(s)) for s in scenes)
    dense = rule_points > 0
    if dense and (data.stable is None or data.plausible is None or data.rule_scenes is None):
        raise ValueError("rule points need a TrialSet with stable, plausible and rule_scenes")
    if semantic and (data.scene_class is None or data.rule_scenes is None):
        raise ValueError("semantic targets need a TrialSet with scene_class and rule_scenes")
    out: dict[str, list] = {n: [] for n in Batch.__dataclass_fields__}
    for s in scenes:
        trials = data.trials_of(s)
        xyz, rgb = data.scene_xyz[s], data.scene_rgb[s]
        if aug is not None:
            keep = kept_points(xyz, aug, rng)
            keep[data.trial_point[trials]] = True
            xyz, rgb = depth_noise(xyz, aug, rng), colour_jitter(rgb, aug, rng)
        else:
            keep = np.ones(len(xyz), bool)
        shift = xyz[data.trial_point[trials]] - data.scene_xyz[s][data.trial_point[trials]]
        # a turn of the box onto itself (AugmentConfig.box_turns): points, aims and yaws turned
        # together; the labels, judged in the scene as simulated, stay as they are
        turns = 1 if aug is None else aug.box_turns
        quarters = int(rng.integers(turns)) * 4 // turns if turns > 1 else 0
        turned = quarter_turn(xyz, quarters) if quarters else xyz
        turn_yaw = quarters * np.pi / 2
        ruled = np.zeros(0, np.int64)
        if dense:
            ruled = pick_rule_points(data.scene_xyz[s], data.trial_xyz[trials, :2], keep, rule_points, rng)
            rule_yaw = data.trial_yaw[trials][rng.integers(len(trials), size=len(ruled))]
            out["rule_xyz"].append(turned[ruled])
            out["rule_feats"].append(rgb[ruled])
            out["rule_label"].append(
                rule_targets(data.rule_scenes[s], data.scene_xyz[s][ruled, :2], rule_yaw)
            )
        # (without rule points the same subset as before they existed)
        forced = np.concatenate([data.trial_point[trials], np.setdiff1d(ruled, data.trial_point[trials])])
        rest = np.setdiff1d(np.flatnonzero(keep), forced)
        fill = max(model.scene_points - len(forced), 0)
        pick = np.concatenate([forced, choose(rng, rest, fill)])[: model.scene_points]
        rng.shuffle(pick)
        out["scene_xyz"].append(turned[pick])
        out["scene_feats"].append(rgb[pick])
        if semantic:
            out["scene_class"].append(data.scene_class[s][pick])
            acting = data.rule_scenes[s].acting
            out["acting_labels"].append(np.array([acting.hard, acting.stackable], np.float32))
        item = data.scene_item[s]
        ipick = choose(rng, np.arange(data.item_xyz.shape[1]), model.item_points)
        ixyz, irgb = data.item_xyz[item][ipick], data.item_rgb[item][ipick]
        spin = float(rng.uniform(0, 2 * np.pi))
        c, si = np.cos(spin), np.sin(spin)
        ixyz = ixyz @ np.array([[c, si, 0], [-si, c, 0], [0, 0, 1]], np.float32)
        if aug is not None:
            irgb = colour_jitter(irgb, aug, rng)
        out["item_xyz"].append(ixyz)
        out["item_feats"].append(irgb)
        pad = np.concatenate([np.arange(len(trials)), np.zeros(k - len(trials), np.int64)])
        aims = data.trial_xyz[trials] + shift
        out["query_xyz"].append((quarter_turn(aims, quarters) if quarters else aims)[pad])
        out["query_feats"].append(rgb[data.trial_point[trials]][pad])
        out["yaw"].append((data.trial_yaw[trials] - spin + turn_yaw)[pad])
        out["label"].append(data.label[trials][pad])
        out["mask"].append(np.arange(k) < len(trials))
        if data.stable is not None and data.plausible is not None:
            out["stable"].append(data.stable[trials][pad])
            out["plausible"].append(data.plausible[trials][pad])
        if dense:
            out["rule_yaw"].append(rule_yaw - spin + turn_yaw)

    def t(name: str, dtype=torch.float32) -> torch.Tensor:
        return torch.from_numpy(np.stack(out[name])).to(dtype)

    sx, qx, ix = t("scene_xyz"), t("query_xyz"), t("item_xyz")
    rx = t("rule_xyz") if dense else None
    return Batch(
        sx,
        input_features(sx, t("scene_feats"), model.features),
        ix,
        input_features(ix, t("item_feats"), model.features),
        qx,
        input_features(qx, t("query_feats"), model.features),
        t("yaw"),
        t("label"),
        t("mask", torch.bool),
        t("stable") if out["stable"] else None,
        t("plausible") if out["plausible"] else None,
        rx,
        None if rx is None else input_features(rx, t("rule_feats"), model.features),
        t("rule_yaw") if dense else None,
        t("rule_label") if dense else None,
        t("scene_class", torch.int64) if semantic else None,
        t("acting_labels") if semantic else None,
    )
