"""Dense inference: an affordance heatmap over every scene point, the best position, the top k.

k query points are picked on the scene by farthest point sampling and scored (for each requested
yaw); their logits are interpolated back to all n scene points (three nearest queries, inverse
distance, one search for all yaws) and squashed by the sigmoid. Where several yaws are scored,
each point keeps its best.

The item backbone depends only on the item cloud (and the seed that picks its subset), so
`AffordancePredictor` keeps the encodings of the last few items and reuses them while the scene
changes: a presented item is encoded once however many scene updates it is scored against.
`compile=True` hands the kernel head to torch.compile (opt-in: minutes on the first call, seconds
from the inductor cache, TORCHINDUCTOR_CACHE_DIR, default /tmp/torchinductor_$USER).

`box_turns` (opt-in, 1 = off) averages over the box's symmetry: the box frame's origin is the
centre of the inner floor, so the scene turned by a half turn about z, with the item yawed a half
turn more, is the same placement problem; the network was never trained to answer both alike.
With 2 (or 4, a square box's quarter turns) each turned view is scored at the same query points
and their logits are averaged before interpolation. Each turn costs one more scene backbone and
kernel scoring pass (1.5-2x the time for 2 turns, measured).
"""

from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pack_affordance import allocator
from pack_affordance.inference.box_fit import check_box_turns, inside_walls, quarter_turn
from pack_affordance.inference.defaults import WALL_MARGIN
from pack_affordance.inference.heatmap import Heatmap
from pack_affordance.network import point_kernels
from pack_affordance.network.checkpoint import load_checkpoint
from pack_affordance.network.ensemble import EnsembleNet, members_of
from pack_affordance.network.model import AffordanceNet, ItemEncoding, input_features
from pack_affordance.network.point_ops import (
    farthest_point_sample,
    gather_points,
    interpolate,
    three_nn_weights,
)
from pack_msgs_py.box import BoxSpec

# What scores a cloud: one network, or an ensemble of them (pack_affordance.network.ensemble).
Network = AffordanceNet | EnsembleNet
# An item's backbone output: one network's, or one per ensemble member.
ItemOutput = ItemEncoding | tuple[ItemEncoding, ...]


class CloudInputError(ValueError):
    """A scene or item cloud the network cannot score (empty, NaN, wrong shape)."""


def check_cloud(xyz: np.ndarray, rgb: np.ndarray | None, what: str, need_rgb: bool) -> None:
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise CloudInputError(f"{what} cloud: xyz must have shape (N, 3), got {xyz.shape}")
    if len(xyz) == 0:
        raise CloudInputError(f"{what} cloud is empty")
    if not np.isfinite(xyz).all():
        raise CloudInputError(
            f"{what} cloud has {int((~np.isfinite(xyz)).any(1).sum())} NaN or infinite points"
        )
    if need_rgb:
        if rgb is None:
            raise CloudInputError(f"{what} cloud has no colours, and this model uses xyz + rgb")
        if np.asarray(rgb).shape != xyz.shape:
            raise CloudInputError(
                f"{what} cloud: rgb shape {np.asarray(rgb).shape} does not match xyz {xyz.shape}"
            )


class Stopwatch:
    """Records the seconds between laps into a dict (or does nothing without one)."""

    def __init__(self, into: dict[str, float] | None):
        self.into, self.t = into, time.perf_counter()

    def lap(self, name: str) -> None:
        if self.into is not None:
            now = time.perf_counter()
            self.into[name] = self.into.get(name, 0.0) + now - self.t
            self.t = now


def in_eval_mode(model: torch.nn.Module) -> None:
    """model.eval() where any module is training: looking costs a third of setting every module's
    flag again (0.4 against 1.25 ms for this network's 187 modules, once a prediction)."""
    if any(m.training for m in model.modules()):
        model.eval()


def subsample(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """k of n indices at random (all of them when n <= k), sorted."""
    return np.arange(n) if n <= k else np.sort(rng.choice(n, size=k, replace=False))


def _tensor(a: np.ndarray, device: torch.device) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, np.float32), device=device)[None]


def _item_input(
    model: Network, item_xyz: np.ndarray, item_rgb: np.ndarray | None, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """The item backbone's input: a seeded subset of item_points (drawn from rng first, before the
    scene's subset, so the scene subset does not depend on whether the item encoding is cached)."""
    cfg = model.config
    device = next(model.parameters()).device
    ipick = subsample(len(item_xyz), cfg.item_points, rng)
    ix = _tensor(np.asarray(item_xyz)[ipick], device)
    irgb = None if item_rgb is None else _tensor(np.asarray(item_rgb)[ipick], device)
    return ix, input_features(ix, irgb, cfg.features)


@torch.no_grad()
def encode_item(
    model: Network, item_xyz: np.ndarray, item_rgb: np.ndarray | None, seed: int = 0
) -> ItemOutput:
    """The item backbone's output for this item cloud, as dense_affordance(seed=seed) computes it."""
    check_cloud(item_xyz, item_rgb, "item", model.config.features == "xyzrgb")
    in_eval_mode(model)
    return model.item(*_item_input(model, item_xyz, item_rgb, np.random.default_rng(seed)))


@torch.no_grad()
def dense_affordance(
    model: Network,
    scene_xyz: np.ndarray,
    scene_rgb: np.ndarray | None,
    item_xyz: np.ndarray,
    item_rgb: np.ndarray | None,
    yaws: tuple[float, ...] = (0.0,),
    query_points: int | None = None,
    seed: int = 0,
    timings: dict[str, float] | None = None,
    item_encoding: ItemOutput | None = None,
    allowed: np.ndarray | None = None,
    box_turns: int = 1,
) -> Heatmap:
    """Score every scene point for placing the item there (bottom centre at the point).

    Both clouds in the box frame's axes; the item's origin at its bottom centre. Each yaw turns the
    item about z before it is placed. Deterministic for a given seed. `timings`, if given, receives
    the seconds spent in each stage (for benchmarks). `item_encoding` (from `encode_item` with the
    same item cloud and seed) skips the item backbone. `allowed` (Y, n) bool, if given, scores 0
    where a yaw's placement is ruled out (`box_fit.inside_walls`), before the best yaw is taken.
    `box_turns` 2 or 4 averages the logits over the scene turned about the box frame's z axis
    (see the module docstring); the frame's origin must be the box's centre.
    """
    clock = Stopwatch(timings)
    cfg = model.config
    need_rgb = cfg.features == "xyzrgb"
    check_cloud(scene_xyz, scene_rgb, "scene", need_rgb)
    check_cloud(item_xyz, item_rgb, "item", need_rgb)
    if len(yaws) == 0:
        raise ValueError("need at least one yaw")
    check_box_turns(box_turns)
    in_eval_mode(model)
    device = next(model.parameters()).device
    rng = np.random.default_rng(seed)
    sx = _tensor(scene_xyz, device)
    if item_encoding is None:
        item_input = _item_input(model, item_xyz, item_rgb, rng)
    else:
        subsample(len(item_xyz), cfg.item_points, rng)  # the same draws, so the same scene subset
    pick = torch.as_tensor(subsample(sx.shape[1], cfg.scene_points, rng), device=device)
    clock.lap("inputs")
    item = model.item(*item_input) if item_encoding is None else item_encoding
    clock.lap("item_backbone")
    k = min(query_points or cfg.query_points, sx.shape[1])
    q = farthest_point_sample(sx, k)
    qx = gather_points(sx, q)
    clock.lap("query_sampling")
    srgb = None if scene_rgb is None else _tensor(scene_rgb, device)
    logits = 0.0
    for turn in range(box_turns):  # the same points and queries, turned; the item yawed as much
        quarters = turn * 4 // box_turns
        tx = quarter_turn(sx, quarters) if quarters else sx
        tf = input_features(tx, srgb, cfg.features)
        enc, support = model.encode_scene(tx[:, pick], tf[:, pick])
        clock.lap("scene_backbone")
        turned_yaws = tuple(float(y) + quarters * np.pi / 2 for y in yaws)
        qt, qf = gather_points(tx, q), gather_points(tf, q)
        logits = logits + model.score_yaws(enc, support, item, qt, qf, turned_yaws)
        clock.lap("kernel_scoring")
    logits = logits / box_turns  # (Y, 1, k)
    idx, w = three_nn_weights(sx, qx)  # one search for every yaw
    dense = interpolate(logits[:, 0].T.unsqueeze(0).contiguous(), idx, w)[0]  # (n, Y)
    probs = torch.sigmoid(dense.T)  # (Y, n)
    if allowed is not None:
        if allowed.shape != tuple(probs.shape):
            raise ValueError(f"allowed must be (yaws, points) {tuple(probs.shape)}, got {allowed.shape}")
        probs = probs * torch.as_tensor(allowed, device=probs.device)
    best, which = probs.max(0)
    clock.lap("interpolation")
    return Heatmap(
        np.asarray(scene_xyz, np.float32),
        best.cpu().numpy(),
        which.cpu().numpy(),
        np.asarray(yaws, np.float64),
        q[0].cpu().numpy(),
        torch.sigmoid(logits[:, 0]).cpu().numpy(),
    )


def compile_head(model: Network) -> Network:
    """Hand the kernel head (its MLP, max pool and critic: most of the network's FLOPs) to
    torch.compile, for dense inference (`head_block`) and for trial scoring (`kernel_tail`, what
    validation runs). Opt-in: the first call compiles (tens of seconds here); later processes load
    inductor's cache (TORCHINDUCTOR_CACHE_DIR, default /tmp/torchinductor_$USER). On this 2-core
    CPU it measured 1.0-1.05x the eager time (the head's products are MKL calls either way, and the
    neighbour searches are outside torch); it is there for devices where fusion pays."""
    for member in members_of(model):  # each network of an ensemble
        member.head_block = torch.compile(member.head_block)
        member.kernel_tail.compile()
    return model


@dataclass(frozen=True)
class ItemFeatures:
    """An item cloud's backbone output, reusable for every scene it is scored against."""

    encoding: ItemOutput
    key: str  # digest of the item cloud, the seed and the model features it was computed for
    seed: int


def item_key(item_xyz: np.ndarray, item_rgb: np.ndarray | None, seed: int, features: str) -> str:
    """Content digest of an item cloud (xyz, rgb as float32), the seed and the model's features.

    By content, not identity: the node hands a new array (the same points) with every request.
    """
    h = hashlib.blake2b(digest_size=16)
    xyz = np.ascontiguousarray(item_xyz, np.float32)
    h.update(f"{features}|{seed}|{xyz.shape}|".encode())
    h.update(xyz.tobytes())
    if item_rgb is not None and features == "xyzrgb":
        h.update(np.ascontiguousarray(item_rgb, np.float32).tobytes())
    return h.hexdigest()


class AffordancePredictor:
    """A loaded checkpoint, ready to score clouds (what nodes, the packer and notebooks hold).

    predict() reuses the item encoding of an item cloud it has seen (the last `item_cache_size`
    items, by content), so a node scoring one presented item against successive scenes runs the
    item backbone once. `compile=True` compiles the kernel head with torch.compile (opt-in; see
    the module docstring for the cost and the cache). `box_turns` 2 or 4 averages every
    prediction over the box's half (quarter) turns (opt-in; the module docstring says why).
    `keep_freed_memory` (on a CPU, default) sets the process's glibc malloc thresholds so freed
    tensors' memory is reused, not handed back and faulted in again (`allocator`: about 0.94x the
    time of a cold prediction; up to 256 MB of freed memory stays resident).
    """

    def __init__(
        self,
        checkpoint: str | Path,
        threads: int | None = None,
        device: str = "cpu",
        compile: bool = False,
        item_cache_size: int = 4,
        box_turns: int = 1,
        keep_freed_memory: bool = True,
    ):
        check_box_turns(box_turns)
        self.box_turns = box_turns
        if threads:
            torch.set_num_threads(threads)
        self.path = Path(checkpoint)
        self.model, self.info = load_checkpoint(self.path)
        self.model.to(torch.device(device))
        self.model.eval()
        if torch.device(device).type == "cpu":
            point_kernels.warm_up()  # compiled now, not in the first prediction
            if keep_freed_memory:
                allocator.keep_freed_memory()
        self.compiled = bool(compile)
        if self.compiled:
            compile_head(self.model)
        self._items: OrderedDict[str, ItemFeatures] = OrderedDict()
        self._cache_size = max(0, int(item_cache_size))
        self._hits = self._misses = 0

    @property
    def features(self) -> str:
        return self.model.config.features

    def encode_item(self, item_xyz: np.ndarray, item_rgb: np.ndarray | None, seed: int = 0) -> ItemFeatures:
        """The item's backbone output for predict(..., item=...), computed once per item."""
        rgb = item_rgb if self.features == "xyzrgb" else None
        key = item_key(item_xyz, rgb, seed, self.features)
        return ItemFeatures(encode_item(self.model, item_xyz, rgb, seed), key, seed)

    def _cached_item(self, item_xyz: np.ndarray, item_rgb: np.ndarray | None, seed: int) -> ItemFeatures:
        rgb = item_rgb if self.features == "xyzrgb" else None
        key = item_key(item_xyz, rgb, seed, self.features)
        hit = self._items.get(key)
        if hit is not None:
            self._hits += 1
            self._items.move_to_end(key)
            return hit
        self._misses += 1
        features = ItemFeatures(encode_item(self.model, item_xyz, rgb, seed), key, seed)
        if self._cache_size:
            self._items[key] = features
            while len(self._items) > self._cache_size:
                self._items.popitem(last=False)
        return features

    def item_cache_info(self) -> dict[str, int]:
        """Hits and misses of the item-encoding cache since construction, and its size now."""
        return {"hits": self._hits, "misses": self._misses, "size": len(self._items)}

    def clear_item_cache(self) -> None:
        self._items.clear()

    def predict(
        self,
        scene_xyz: np.ndarray,
        scene_rgb: np.ndarray | None,
        item_xyz: np.ndarray,
        item_rgb: np.ndarray | None,
        yaws: tuple[float, ...] = (0.0,),
        seed: int = 0,
        item: ItemFeatures | None = None,
        timings: dict[str, float] | None = None,
        box: BoxSpec | None = None,
        wall_margin: float = WALL_MARGIN,
        box_turns: int | None = None,
    ) -> Heatmap:
        """The heatmap of dense_affordance; the item encoding comes from `item` (encode_item with
        this item cloud and seed) or from the cache, and is computed only for an unseen item.
        With `box`, placements whose footprint would come closer than `wall_margin` to its inner
        walls score 0 (`box_fit.inside_walls`: the cloud never shows the walls, the packer knows
        them). `box_turns` (default: the predictor's) as dense_affordance's."""
        need_rgb = self.features == "xyzrgb"
        check_cloud(item_xyz, item_rgb, "item", need_rgb)
        turns = self.box_turns if box_turns is None else box_turns
        check_box_turns(turns, box)
        if item is None:
            item = self._cached_item(item_xyz, item_rgb, seed)
        elif item.seed != seed:
            raise ValueError(f"item features were computed for seed {item.seed}, not {seed}")
        return dense_affordance(
            self.model,
            scene_xyz,
            scene_rgb,
            item_xyz,
            item_rgb,
            yaws,
            seed=seed,
            timings=timings,
            item_encoding=item.encoding,
            allowed=None if box is None else inside_walls(scene_xyz, item_xyz, yaws, box, wall_margin),
            box_turns=turns,
        )
