"""Training: BCE on trial outcomes, class balance, validation on held-out scenes, best checkpoint kept.

Output folder:
    best.pt      the checkpoint with the best validation average precision (what to ship)
    last.pt      the latest epoch, with optimizer state: `--resume` continues from it
    log.csv      one row per epoch: loss, throughput, validation metrics
    curves.png   loss and validation metrics per epoch
    summary.json the final figures
Deterministic from the seed: epoch e draws its batches and augmentation from (seed, e), so a
resumed run continues exactly as an uninterrupted one would.

Under torchrun (see pack_affordance.training.distributed) each rank trains on its share of the shards with
DistributedDataParallel; rank 0 alone validates and writes the output folder.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from pack_affordance import allocator
from pack_affordance.network.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
from pack_affordance.network.model import AffordanceNet, ModelConfig, parameter_count, score_logit
from pack_affordance.network.semantic_aux import SemanticOutputs, semantic_loss
from pack_affordance.training import distributed as dist_mod
from pack_affordance.training.augment import AugmentConfig
from pack_affordance.training.data import TrialSet, make_batch
from pack_affordance.training.metrics import binary_metrics
from pack_msgs_py.cloud_files import atomic_write

ClassBalance = Literal["none", "sqrt", "balanced"]
LOG_FIELDS = [
    "epoch",
    "lr",
    "train_loss",
    "train_trials_per_s",
    "wall_s",
    "val_loss",
    "val_accuracy",
    "val_precision",
    "val_recall",
    "val_f1",
    "val_ap",
    "val_best_f1",
]


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 15
    batch_scenes: int = 8
    lr: float = 1e-3
    weight_decay: float = 1e-5
    lr_decay: float = 0.85  # per epoch
    class_balance: ClassBalance = "sqrt"  # positive weight: 1, sqrt(neg/pos) or neg/pos
    pos_weight: float | None = None  # a fixed positive weight instead of class_balance
    seed: int = 0
    threads: int | None = None  # torch threads (default: torch's choice)
    # Factored models only: scene points per scene and batch whose plausibility target is the rule
    # at the item's expected rest there (pack_affordance.training.rule_targets); 0: trials alone.
    rule_points: int = 0
    # Models with semantic_aux only: the weight of pack_affordance.network.semantic_aux's loss (a mean per
    # scene point and item) against the placement loss (a mean per trial).
    semantic_weight: float = 1.0
    # Wall-clock budget of the epochs (training + validation, log.csv's wall_s): no epoch starts
    # that would end past it, judged by the longest epoch so far; the first always runs. None: all
    # `epochs`. How `make train` keeps to the 60 min per model on the development machine.
    budget_minutes: float | None = None
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def __post_init__(self) -> None:
        if self.budget_minutes is not None and not self.budget_minutes >= 0:
            raise ValueError(
                f"budget_minutes must be 0 or more (or null for no budget), got {self.budget_minutes}"
            )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        d = dict(d)
        aug = d.pop("augment", {})
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown training config keys {unknown}")
        if not isinstance(aug, dict):
            raise ValueError("augment must be a mapping")
        bad = sorted(set(aug) - set(AugmentConfig.__dataclass_fields__))
        if bad:
            raise ValueError(f"unknown augment keys {bad}")
        return cls(**d, augment=AugmentConfig(**aug))


def same_except_epochs(saved: dict, config: TrainConfig) -> bool:
    """A run may be resumed with more (or fewer) epochs or another budget, but nothing else may
    change (settings added to TrainConfig since the run started count as their defaults)."""
    length = {"epochs": 0, "budget_minutes": None}
    defaults = TrainConfig().to_dict()
    augment = {**defaults["augment"], **saved.get("augment", {})}  # new augment keys alike
    return {**defaults, **saved, **length, "augment": augment} == {**config.to_dict(), **length}


def over_budget(config: TrainConfig, rows: list[dict]) -> bool:
    """Whether the next epoch would end past ``config.budget_minutes`` (rows: log.csv's, whose
    wall_s is cumulative)."""
    if config.budget_minutes is None or not rows:
        return False
    walls = [0.0] + [float(r["wall_s"]) for r in rows]
    longest = max(b - a for a, b in zip(walls, walls[1:]))
    return walls[-1] + longest >= 60.0 * config.budget_minutes


def positive_weight(rate: float, balance: ClassBalance) -> float:
    """Weight of a positive trial in the loss, from the positive rate of the training trials."""
    if balance == "none" or rate <= 0 or rate >= 1:
        return 1.0
    ratio = (1 - rate) / rate
    return math.sqrt(ratio) if balance == "sqrt" else ratio


def batch_logits(model: torch.nn.Module, batch) -> torch.Tensor:
    """The network's logits for every trial of a batch."""
    return model(
        batch.scene_xyz,
        batch.scene_feats,
        batch.item_xyz,
        batch.item_feats,
        batch.query_xyz,
        batch.query_feats,
        batch.yaw,
    )


def batch_weight(batch, pos_weight: float) -> torch.Tensor:
    """Each trial's loss weight: positives weighted by pos_weight, padding by zero."""
    return torch.where(batch.label > 0.5, pos_weight, 1.0) * batch.mask


def score_loss_sum(logits: torch.Tensor, batch, weight: torch.Tensor) -> torch.Tensor:
    """The weighted BCE of the placement score over the batch's trials, summed."""
    return F.binary_cross_entropy_with_logits(logits, batch.label, weight=weight, reduction="sum")


def batch_loss(model: AffordanceNet, batch, pos_weight: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The weighted BCE of the placement score on the batch's trials (what validation reports)."""
    logits = batch_logits(model, batch)
    weight = batch_weight(batch, pos_weight)
    return score_loss_sum(logits, batch, weight) / weight.sum().clamp_min(1e-9), logits


def config_of(model: torch.nn.Module) -> ModelConfig:
    """The model's config, also under DistributedDataParallel."""
    return getattr(model, "module", model).config


def factored_of(model: torch.nn.Module) -> bool:
    return bool(config_of(model).factored)


def model_outputs(model: torch.nn.Module, batch) -> tuple[torch.Tensor, SemanticOutputs | None]:
    """One forward pass for training: the logits (B, K) of the batch's trials, or for a factored
    model the critic's parts (B, K + R, 2) at its trials and rule points; and for a model with
    semantic_aux its auxiliary heads' outputs (else None)."""
    cfg = config_of(model)
    if cfg.factored and (batch.stable is None or batch.plausible is None):
        raise ValueError("a factored model trains on batches with each trial's stability and plausibility")
    if cfg.semantic_aux and (batch.scene_class is None or batch.acting_labels is None):
        raise ValueError(
            "a model with semantic_aux trains on batches with scene classes (make_batch(semantic=True))"
        )
    query_xyz, query_feats, yaw = batch.query_xyz, batch.query_feats, batch.yaw
    if cfg.factored and batch.rule_xyz is not None:
        query_xyz = torch.cat([query_xyz, batch.rule_xyz], 1)
        query_feats = torch.cat([query_feats, batch.rule_feats], 1)
        yaw = torch.cat([yaw, batch.rule_yaw], 1)
    result = model(
        batch.scene_xyz,
        batch.scene_feats,
        batch.item_xyz,
        batch.item_feats,
        query_xyz,
        query_feats,
        yaw,
        cfg.factored,
        cfg.semantic_aux,
    )
    return result if cfg.semantic_aux else (result, None)


def placement_loss_sum(out: torch.Tensor, batch, weight: torch.Tensor, factored: bool) -> torch.Tensor:
    """The placement loss summed over the batch (``out`` from model_outputs): the weighted BCE of
    the placement score; for a factored model also the BCE of its stability logit on every trial, of
    its plausibility logit on the trials that stayed put, and on the rule points (weighted to
    count as much as the batch's trials together)."""
    if not factored:
        return score_loss_sum(out, batch, weight)
    k = batch.query_xyz.shape[1]
    trial = out[:, :k]
    mask = batch.mask.float()
    bce = F.binary_cross_entropy_with_logits
    loss = score_loss_sum(score_logit(trial), batch, weight)
    loss = loss + bce(trial[..., 0], batch.stable, weight=mask, reduction="sum")
    loss = loss + bce(trial[..., 1], batch.plausible, weight=mask * batch.stable, reduction="sum")
    if batch.rule_xyz is not None and batch.rule_label.numel():
        per_point = mask.sum() / batch.rule_label.numel()
        loss = loss + per_point * bce(out[:, k:, 1], batch.rule_label, reduction="sum")
    return loss


def training_loss_sum(
    model: torch.nn.Module, batch, pos_weight: float, semantic_weight: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """(sum of the training loss over the batch, the trials' total weight): `placement_loss_sum`,
    plus for a model with semantic_aux its auxiliary loss (pack_affordance.network.semantic_aux, a mean)
    times ``semantic_weight`` times the trials' weight, so that it counts against the trials' mean.
    Normalised by the trials' weight alone, a plain model's loss is exactly batch_loss's."""
    weight = batch_weight(batch, pos_weight)
    out, heads = model_outputs(model, batch)
    loss = placement_loss_sum(out, batch, weight, config_of(model).factored)
    if heads is not None:
        aux = semantic_loss(heads, batch.scene_xyz, batch.scene_class, batch.acting_labels)
        loss = loss + semantic_weight * weight.sum() * aux
    return loss, weight.sum()


@torch.no_grad()
def evaluate(
    model: AffordanceNet,
    data: TrialSet,
    batch_scenes: int,
    seed: int,
    pos_weight: float = 1.0,
    progress=False,
) -> tuple[dict, np.ndarray, np.ndarray]:
    """Validation metrics over every trial of `data` (no augmentation; fixed point subsets)."""
    model.eval()
    device = model_device(model)
    rng = np.random.default_rng(seed)
    scores, labels, losses, counts = [], [], [], []
    for start in tqdm(range(0, data.num_scenes, batch_scenes), desc="validating", disable=not progress):
        scenes = np.arange(start, min(start + batch_scenes, data.num_scenes))
        batch = make_batch(data, scenes, model.config, None, rng).to(device)
        loss, logits = batch_loss(model, batch, pos_weight)
        m = batch.mask
        scores.append(torch.sigmoid(logits[m]).cpu().numpy())
        labels.append(batch.label[m].cpu().numpy() > 0.5)
        losses.append(float(loss) * int(m.sum()))
        counts.append(int(m.sum()))
    s, y = np.concatenate(scores), np.concatenate(labels)
    metrics = binary_metrics(s, y)
    metrics["loss"] = sum(losses) / max(sum(counts), 1)
    return metrics, s, y


def model_device(model: torch.nn.Module) -> torch.device:
    return next(model.parameters()).device


def fit_operating_threshold(
    path: Path, train_set: TrialSet, val_set: TrialSet, config: TrainConfig, progress: bool
) -> dict:
    """Fit the decision threshold of the best checkpoint on the *training* scenes (the F1-optimal
    one; the class weight moves it away from 0.5), store it in the checkpoint, and report the
    held-out metrics at it. Held-out scenes never choose it. Done once per checkpoint."""
    model, info = load_checkpoint(path)
    if "threshold" in info:
        return info
    fitted, _, _ = evaluate(model, train_set, config.batch_scenes, config.seed + 1, progress=progress)
    threshold = fitted["best_threshold"]
    _, scores, labels = evaluate(model, val_set, config.batch_scenes, config.seed)
    info |= {"threshold": threshold, "validation_at_threshold": binary_metrics(scores, labels, threshold)}
    save_checkpoint(path, model, info)
    return info


def save_curves_png(path: Path, rows: list[dict], title: str) -> Path:

    from pack_sim.topview import new_figure, save_figure

    ep = [int(r["epoch"]) for r in rows]
    fig, (a, b) = new_figure(1, 2, figsize=(11, 4))
    a.plot(ep, [float(r["train_loss"]) for r in rows], "o-", label="train (augmented)")
    a.plot(ep, [float(r["val_loss"]) for r in rows], "o-", label="validation")
    a.set_xlabel("epoch")
    a.set_ylabel("weighted BCE")
    a.legend()
    a.grid(alpha=0.3)
    for key in ("val_f1", "val_ap", "val_precision", "val_recall"):
        b.plot(ep, [float(r[key]) for r in rows], "o-", label=key[4:])
    b.set_ylim(0, 1)
    b.set_xlabel("epoch")
    b.legend()
    b.grid(alpha=0.3)
    b.set_title("validation (held-out scenes, threshold 0.5)")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def _write_log(path: Path, rows: list[dict]) -> None:
    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, LOG_FIELDS)
            w.writeheader()
            w.writerows(rows)

    atomic_write(path, write)


def resume_state(
    out: Path,
    model: AffordanceNet,
    optimizer: torch.optim.Optimizer,
    model_config: ModelConfig,
    config: TrainConfig,
) -> tuple[int, float, float, list[dict]]:
    """(first epoch to run, best validation AP, wall seconds, log rows) from out/last.pt, loading the
    model and optimizer state; a fresh start if there is none. Another config is an error."""
    if not (out / "last.pt").is_file():
        return 0, -1.0, 0.0, []
    last = read_checkpoint(out / "last.pt")
    saved_model = ModelConfig.from_dict(last["model_config"])  # fields added since count as their defaults
    if saved_model != model_config or not same_except_epochs(last["train_config"], config):
        raise ValueError(f"{out / 'last.pt'} was trained with another config; use a fresh output folder")
    model.load_state_dict(last["state_dict"])
    optimizer.load_state_dict(last["optimizer"])
    return last["epoch"] + 1, last["best_ap"], last["wall_s"], last["rows"]


def train_epoch(
    model: AffordanceNet,
    optimizer: torch.optim.Optimizer,
    train_set: TrialSet,
    model_config: ModelConfig,
    config: TrainConfig,
    epoch: int,
    pos_weight: float,
    progress: bool,
) -> tuple[float, int, float]:
    """One pass over the training scenes, seeded by (seed, epoch): (mean loss, trials, seconds)."""
    lr = config.lr * config.lr_decay**epoch
    for g in optimizer.param_groups:
        g["lr"] = lr
    model.train()
    rng = np.random.default_rng([config.seed, epoch])
    torch.manual_seed(config.seed * 1000 + epoch)
    order = rng.permutation(train_set.num_scenes)
    batches = [order[i : i + config.batch_scenes] for i in range(0, len(order), config.batch_scenes)]
    t0, total, n_trials = time.perf_counter(), 0.0, 0
    bar = tqdm(batches, desc=f"epoch {epoch + 1}/{config.epochs}", unit="batch", disable=not progress)
    for scenes in bar:
        semantic = model_config.semantic_aux
        batch = make_batch(train_set, scenes, model_config, config.augment, rng, config.rule_points, semantic)
        loss_sum, weight_sum = training_loss_sum(
            model, batch.to(model_device(model)), pos_weight, config.semantic_weight
        )
        loss = loss_sum / weight_sum.clamp_min(1e-9)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        k = int(batch.mask.sum())
        total += float(loss.detach()) * k
        n_trials += k
        bar.set_postfix(
            loss=f"{total / n_trials:.3f}", trials_s=f"{n_trials / (time.perf_counter() - t0):.0f}"
        )
    return total / max(n_trials, 1), n_trials, time.perf_counter() - t0


def train_epoch_parts(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    parts: dict[int, TrialSet],
    scenes_per_rank: list[int],
    model_config: ModelConfig,
    config: TrainConfig,
    epoch: int,
    pos_weight: float,
    progress: bool,
    ddp: bool,
) -> tuple[float, int, float]:
    """One data-parallel epoch: every step is one global batch made of one part per rank (see
    distributed.epoch_plan). `parts` holds the ranks this process computes: its own under DDP
    (`ddp`: gradients averaged by DistributedDataParallel), or all of them in one process, which then
    accumulates their gradients: the same step. Returns global (mean loss, trials, seconds)."""
    world = len(scenes_per_rank)
    lr = config.lr * config.lr_decay**epoch
    for g in optimizer.param_groups:
        g["lr"] = lr
    model.train()
    torch.manual_seed(config.seed * 1000 + epoch)
    device = model_device(model)
    plan = dist_mod.epoch_plan(scenes_per_rank, config.batch_scenes, config.seed, epoch)
    t0, total, n_trials = time.perf_counter(), 0.0, 0
    bar = tqdm(plan, desc=f"epoch {epoch + 1}/{config.epochs}", unit="batch", disable=not progress)
    for step, scene_lists in enumerate(bar):
        batches = {
            r: make_batch(
                data,
                scene_lists[r],
                model_config,
                config.augment,
                np.random.default_rng([config.seed, epoch, step, r]),
                config.rule_points,
                model_config.semantic_aux,
            ).to(device)
            for r, data in parts.items()
        }
        local_w = sum(float(batch_weight(b, pos_weight).sum()) for b in batches.values())
        global_w = max(dist_mod.all_reduce_sum(local_w, device) if ddp else local_w, 1e-9)
        optimizer.zero_grad(set_to_none=True)
        for b in batches.values():
            loss_sum, _ = training_loss_sum(model, b, pos_weight, config.semantic_weight)
            # DDP averages gradients over the ranks: scale by world so the sum over parts survives.
            (loss_sum * (world if ddp else 1) / global_w).backward()
            total += float(loss_sum.detach())
            n_trials += int(b.mask.sum())
        optimizer.step()
        bar.set_postfix(trials_s=f"{n_trials / (time.perf_counter() - t0):.0f}")
    seconds = time.perf_counter() - t0
    if ddp:
        total = dist_mod.all_reduce_sum(total, device)
        n_trials = int(dist_mod.all_reduce_sum(float(n_trials), device))
    return total / max(n_trials, 1), n_trials, seconds


def epoch_row(epoch: int, lr: float, loss: float, trials_per_s: float, wall: float, metrics: dict) -> dict:
    """One line of log.csv (formatted for reading)."""
    return {
        "epoch": epoch + 1,
        "lr": f"{lr:.3g}",
        "train_loss": f"{loss:.4f}",
        "train_trials_per_s": f"{trials_per_s:.1f}",
        "wall_s": f"{wall:.0f}",
        **{f"val_{k}": f"{metrics[k]:.4f}" for k in ("loss", "accuracy", "precision", "recall", "f1", "ap")},
        "val_best_f1": f"{metrics['best_f1']:.4f}",
    }


def train(
    train_set: TrialSet,
    val_set: TrialSet,
    model_config: ModelConfig,
    config: TrainConfig,
    out: str | Path,
    data_info: dict,
    resume: bool = False,
    progress: bool = True,
    device: str = "cpu",
    dist: dist_mod.Dist | None = None,
) -> dict:
    """Train and validate every epoch; returns the summary (also written to out/summary.json).

    Checkpoints are always saved with CPU tensors, whatever `device` trained them. With `dist`
    (under torchrun, the process group joined), `train_set` is this rank's share of the training
    scenes; rank 0 validates and writes, the other ranks return an empty summary."""
    dist = dist or dist_mod.Dist()
    if config.rule_points and not model_config.factored:
        raise ValueError("rule_points trains the plausibility logit of a factored model: set model.factored")
    for name, trials in (("training", train_set), ("validation", val_set)):
        positives = int(np.count_nonzero(trials.label))
        if positives == 0 or positives == len(trials.label):
            raise ValueError(
                f"the {name} scenes hold {positives} positive trials of {len(trials.label)}: with one "
                "class only, the loss or the validation AP is undefined and no epoch can be best; "
                "generate more scenes (or check the labels)"
            )
    out = Path(out)
    if dist.is_main:
        out.mkdir(parents=True, exist_ok=True)
    dist_mod.barrier()
    if config.threads:
        torch.set_num_threads(config.threads)
    if torch.device(device).type == "cpu":
        allocator.keep_freed_memory()  # freed tensors reused: about 1.1x the trials/s (allocator)
    torch.manual_seed(config.seed)
    model = AffordanceNet(model_config).to(torch.device(device))
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    pos_rate = train_set.positive_rate
    if dist.active:  # one positive weight for all ranks: the rate of all their training trials
        pos_rate = dist_mod.all_reduce_sum(float(np.count_nonzero(train_set.label)), device) / max(
            dist_mod.all_reduce_sum(float(len(train_set.label)), device), 1.0
        )
    pos_weight = config.pos_weight or positive_weight(pos_rate, config.class_balance)
    start_epoch, best_ap, wall, rows = (
        resume_state(out, model, optimizer, model_config, config) if resume else (0, -1.0, 0.0, [])
    )
    info = {
        "data": data_info,
        "train_config": config.to_dict(),
        "positive_rate": pos_rate,
        "pos_weight": pos_weight,
        "train_scenes": train_set.num_scenes,
        "train_trials": int(len(train_set.label)),
        "val_scenes": val_set.num_scenes,
        "val_trials": int(len(val_set.label)),
        "parameters": parameter_count(model),
    }
    title = f"{model_config.features} model on {data_info.get('labels', '?')} labels"
    net: torch.nn.Module = model
    scenes_per_rank = [train_set.num_scenes]
    if dist.active:
        from torch.nn.parallel import DistributedDataParallel

        net = DistributedDataParallel(model, device_ids=[model_device(model)] if device != "cpu" else None)
        scenes_per_rank = dist_mod.all_gather_int(train_set.num_scenes, dist, model_device(model))
        info["world_size"] = dist.world
        info["train_scenes"] = sum(scenes_per_rank)
        info["train_trials"] = int(dist_mod.all_reduce_sum(float(len(train_set.label)), model_device(model)))
    stopped_by_budget = False
    for epoch in range(start_epoch, config.epochs):
        stop = over_budget(config, rows) if dist.is_main else False
        if dist.active and config.budget_minutes is not None:  # rank 0's clock decides for all
            stop = dist_mod.all_reduce_sum(float(stop), model_device(model)) > 0
        if stop:
            stopped_by_budget = True
            if progress and dist.is_main:
                tqdm.write(f"budget: {config.budget_minutes:g} min reached after {len(rows)} epochs")
            break
        t0 = time.perf_counter()
        if dist.active:
            loss, n_trials, train_s = train_epoch_parts(
                net,
                optimizer,
                {dist.rank: train_set},
                scenes_per_rank,
                model_config,
                config,
                epoch,
                pos_weight,
                progress and dist.is_main,
                ddp=True,
            )
        else:
            loss, n_trials, train_s = train_epoch(
                model, optimizer, train_set, model_config, config, epoch, pos_weight, progress
            )
        if not dist.is_main:
            continue  # rank 0 validates and writes; the others go on to the next epoch's first step
        metrics, _, _ = evaluate(model, val_set, config.batch_scenes, config.seed, pos_weight)
        wall += time.perf_counter() - t0
        lr = config.lr * config.lr_decay**epoch
        row = epoch_row(epoch, lr, loss, n_trials / train_s, wall, metrics)
        rows.append(row)
        if progress:
            tqdm.write(
                f"epoch {epoch + 1}: loss {row['train_loss']} | val F1 {row['val_f1']} AP {row['val_ap']}"
                f" P {row['val_precision']} R {row['val_recall']} | {row['train_trials_per_s']} trials/s"
            )
        if metrics["ap"] > best_ap:
            best_ap = metrics["ap"]
            save_checkpoint(
                out / "best.pt", model, info | {"epoch": epoch + 1, "validation": metrics, "wall_s": wall}
            )
        save_checkpoint(
            out / "last.pt",
            model,
            info,
            optimizer=optimizer.state_dict(),
            epoch=epoch,
            best_ap=best_ap,
            wall_s=wall,
            rows=rows,
            train_config=config.to_dict(),
        )
        _write_log(out / "log.csv", rows)
        save_curves_png(out / "curves.png", rows, title)
    if not dist.is_main:
        dist_mod.barrier()  # wait for rank 0's last checkpoint and threshold
        return {}
    best = fit_operating_threshold(out / "best.pt", train_set, val_set, config, progress)
    summary = {
        "best_epoch": best["epoch"],
        "validation": best["validation"],
        "threshold": best["threshold"],
        "validation_at_threshold": best["validation_at_threshold"],
        "wall_s": round(wall, 1),
        "epochs_run": len(rows),
        "stopped_by_budget": stopped_by_budget,
        "positive_rate": pos_rate,
        "pos_weight": pos_weight,
        "train_trials": info["train_trials"],
        "val_trials": info["val_trials"],
        "parameters": info["parameters"],
        "data": data_info,
        "checkpoint": str(out / "best.pt"),
    }
    text = json.dumps(summary, indent=2)
    atomic_write(out / "summary.json", lambda tmp: tmp.write_text(text))
    dist_mod.barrier()
    return summary
