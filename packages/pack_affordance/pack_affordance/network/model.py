"""The affordance network: O2O-Afford's item-as-kernel architecture on 6D (xyz + rgb) clouds.

    scene S (n x C) --PointNet++ seg--> F_S (per point, f1)
    item  O (m x C) --PointNet++ -----> F_O (per kernel point, f2), F_g (global, fg)
    for a query scene point p and yaw:
        kernel = the item's kernel points, turned by the yaw, bottom centre moved to p
        F_S interpolated at every kernel point (three nearest scene points, inverse distance; or,
            with `kernel_lattice`, trilinearly between lattice nodes that hold that value)
        [that, F_O, kernel offset] --shared MLP, max pool--> F_SO (f3)
        [F_S(p), F_g, F_SO] --MLP--> one logit; sigmoid -> affordance a(p)

Changes from O2O-Afford, for this CPU (see ModelConfig for the sizes and docs/model_card.md):
- radii scaled to a 0.4 m box and 5-25 cm items; the scene backbone sees `scene_points` of the
  cloud and the item backbone `item_points` (farthest point samples); the kernel uses the item's
  first `kernel_points` farthest point samples (O2O: 1000 item points). The heatmap still covers
  every scene point (inference.py interpolates the scores back).
- the item backbone runs once per item; the placement yaw turns the kernel, and the kernel MLP
  sees each kernel point's turned offset (O2O bakes the yaw into the item cloud and reruns it).
- first linear layers are applied before grouping/interpolation (exact, see pointnet2.py).

Dense inference scores one yaw for all query points at once (`score_yaws`): the kernel offsets and
their linear terms are then the same for every query, F_S at the queries is computed once for all
yaws, and the kernel MLP runs in blocks of queries that stay in cache. Same values as `score`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from pack_affordance.network.lattice import lattice_read
from pack_affordance.network.point_ops import gather_points, interpolate, three_nn_weights, weighted_rows
from pack_affordance.network.pointnet2 import (
    BatchNormLast,
    FeaturePropagation,
    GlobalSetAbstraction,
    SetAbstraction,
    cached_fold,
    max_pool,
    mlp_tail,
    run_folded,
    run_tail,
)
from pack_affordance.network.semantic_aux import SemanticOutputs, item_head, scene_head

# Rows (query x kernel points) per block of the dense kernel MLP: 16384 x 64 channels is 4 MB, in
# cache; MKL's sgemm runs these 64-wide products at full speed from about 8192 rows (2 threads).
HEAD_BLOCK_ROWS = 16384

ARCHITECTURE = "o2o-6d/1"  # bump when a change makes old checkpoints meaningless
Features = Literal["xyzrgb", "xyz"]


@dataclass(frozen=True)
class SALayer:
    npoint: int
    radius: float
    nsample: int
    widths: tuple[int, ...]


def _sa(npoint: int, radius: float, nsample: int, *widths: int) -> SALayer:
    return SALayer(npoint, radius, nsample, tuple(widths))


@dataclass(frozen=True)
class ModelConfig:
    """Everything that fixes the network's shape; saved in every checkpoint and checked on load."""

    features: Features = "xyzrgb"
    f1: int = 64  # scene per-point feature
    f2: int = 64  # item per-point feature
    f3: int = 64  # pooled kernel feature
    fg: int = 64  # item global feature
    scene_points: int = 4096  # points of the scene cloud the backbone sees
    item_points: int = 1024  # points of the item cloud the backbone sees
    kernel_points: int = 128  # item points in the kernel
    query_points: int = 512  # k: scored scene points in dense inference
    scene_sa: tuple[SALayer, ...] = (
        _sa(512, 0.04, 32, 32, 32, 64),
        _sa(128, 0.08, 32, 64, 64, 128),
        _sa(32, 0.16, 16, 128, 128, 256),
        _sa(8, 0.32, 8, 256, 256, 256),
    )
    scene_fp: tuple[tuple[int, ...], ...] = ((256, 256), (256, 128), (128, 128), (128, 64))
    item_sa: tuple[SALayer, ...] = (_sa(256, 0.03, 32, 32, 32, 64), _sa(64, 0.06, 32, 64, 64, 128))
    item_global: tuple[int, ...] = (128, 128, 256)
    item_fp: tuple[tuple[int, ...], ...] = ((128, 128), (128, 64), (64, 64))
    kernel_widths: tuple[int, ...] = (64, 64, 64)
    critic_hidden: int = 64
    # The kernel MLP also sees the query point's position, so each kernel point can compare the
    # scene features it reads (which carry their centres' positions) with where it stands: how far
    # the nearest surface or wall is (O2O-Afford's kernel sees only the offset within the item).
    kernel_query: bool = False
    # Two critic outputs instead of one: a stability logit and a plausibility logit (plausible if it
    # stays put), the score being their product P(stable) * P(plausible | stable). Training gives
    # the first every trial's simulated stability and the second the rule at many more points of
    # each scene than were dropped on (pack_affordance.training.rule_targets); the score is still one logit.
    factored: bool = False
    # Training-only heads that learn each scene point's class and distance to either class, and the
    # acting item's labels (pack_affordance.network.semantic_aux); inference is the same network without them.
    semantic_aux: bool = False
    # Lattice spacing (m) at which the kernel reads the scene (pack_affordance.network.lattice): each kernel
    # point blends the values of its eight lattice corners, each corner's the three-nearest-centre
    # interpolation; 0: that interpolation at every kernel point itself (O2O-Afford), exact and
    # the costliest search of dense inference.
    kernel_lattice: float = 0.0
    architecture: str = ARCHITECTURE

    def __post_init__(self) -> None:
        if self.features not in ("xyzrgb", "xyz"):
            raise ValueError(f"features must be 'xyzrgb' or 'xyz', got {self.features!r}")
        object.__setattr__(
            self, "scene_sa", tuple(s if isinstance(s, SALayer) else SALayer(**s) for s in self.scene_sa)
        )
        object.__setattr__(
            self, "item_sa", tuple(s if isinstance(s, SALayer) else SALayer(**s) for s in self.item_sa)
        )
        for s in (*self.scene_sa, *self.item_sa):
            object.__setattr__(s, "widths", tuple(s.widths))
        object.__setattr__(self, "scene_fp", tuple(tuple(w) for w in self.scene_fp))
        object.__setattr__(self, "item_fp", tuple(tuple(w) for w in self.item_fp))
        for name in ("item_global", "kernel_widths"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if len(self.scene_fp) != len(self.scene_sa):
            raise ValueError("scene_fp needs one layer per scene_sa layer")
        if len(self.item_fp) != len(self.item_sa) + 1:
            raise ValueError("item_fp needs one layer per item_sa layer plus one for the global layer")
        if self.kernel_points > self.item_sa[0].npoint:
            raise ValueError("kernel_points cannot exceed the item's first set-abstraction npoint")
        if self.kernel_widths[-1] != self.f3:
            raise ValueError("the last kernel width is f3")
        if not self.kernel_lattice >= 0:
            raise ValueError(f"kernel_lattice is a spacing in metres (0: off), got {self.kernel_lattice}")

    @property
    def in_channels(self) -> int:
        return 6 if self.features == "xyzrgb" else 3

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown model config keys {unknown}")
        return cls(**d)


def input_features(xyz: torch.Tensor, rgb: torch.Tensor | None, features: Features) -> torch.Tensor:
    """Per-point input channels: xyz (metres) and rgb (0-255, as in clouds) scaled to [0, 1], or xyz
    alone (O2O)."""
    if features == "xyz":
        return xyz
    if rgb is None:
        raise ValueError("the xyzrgb model needs colours")
    return torch.cat([xyz, rgb.to(xyz.dtype) / 255.0], -1)


def set_abstraction_stack(layers: tuple[SALayer, ...], in_channels: int) -> tuple[nn.ModuleList, list[int]]:
    """The set-abstraction layers and the feature width of each level (input level first)."""
    stack, channels = nn.ModuleList(), [in_channels]
    for s in layers:
        stack.append(SetAbstraction(s.npoint, s.radius, s.nsample, channels[-1], list(s.widths)))
        channels.append(s.widths[-1])
    return stack, channels


def abstract(
    stack: nn.ModuleList, xyz: torch.Tensor, feats: torch.Tensor
) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
    """(xyz, features) of every level, input first, and the first layer's centre indices."""
    levels = [(xyz, feats)]
    first_idx = None
    for sa in stack:
        centres, f, idx = sa(*levels[-1])
        first_idx = idx if first_idx is None else first_idx
        levels.append((centres, f))
    return levels, first_idx


def linear_bn_relu(a: int, b: int, bias: bool = False) -> nn.Sequential:
    return nn.Sequential(nn.Linear(a, b, bias=bias), BatchNormLast(b), nn.ReLU())


class SceneEncoding(NamedTuple):
    """What the scene backbone keeps for per-point queries: the finest level's propagated features."""

    l1_xyz: torch.Tensor  # (B, S1, 3) first-level centres
    l1_feats: torch.Tensor  # (B, S1, C)
    l1_idx: torch.Tensor  # (B, S1) indices of those centres in the backbone's input


class SceneBackbone(nn.Module):
    """PointNet++ segmentation network; F_S is evaluated at any point whose input features are known."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.sa, level_channels = set_abstraction_stack(cfg.scene_sa, cfg.in_channels)
        self.fp = nn.ModuleList()
        coarse = level_channels[-1]
        for depth, widths in zip(range(len(cfg.scene_sa) - 1, -1, -1), cfg.scene_fp):
            self.fp.append(FeaturePropagation(coarse, level_channels[depth], list(widths)))
            coarse = widths[-1]
        self.out = linear_bn_relu(coarse, cfg.f1)

    def encode(self, xyz: torch.Tensor, feats: torch.Tensor) -> SceneEncoding:
        levels, l1_idx = abstract(self.sa, xyz, feats)
        up = levels[-1][1]
        for fp, depth in zip(self.fp[:-1], range(len(self.sa) - 1, 0, -1)):
            up = fp(levels[depth][0], levels[depth + 1][0], up, levels[depth][1])
        return SceneEncoding(levels[1][0], up, l1_idx)

    def point_features(self, enc: SceneEncoding, xyz: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
        """F_S (B, P, f1) at scene points xyz (B, P, 3) with input features feats (B, P, C)."""
        return self.out(self.fp[-1](xyz, enc.l1_xyz, enc.l1_feats, feats))


class ItemEncoding(NamedTuple):
    kernel_xyz: torch.Tensor  # (B, K, 3) in the item's frame (origin at its bottom centre)
    kernel_feats: torch.Tensor  # (B, K, f2) F_O
    global_feat: torch.Tensor  # (B, fg) F_g


class ItemBackbone(nn.Module):
    """PointNet++ with a global layer; per-point features at the kernel points and a global feature."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.kernel_points = cfg.kernel_points
        self.sa, level_channels = set_abstraction_stack(cfg.item_sa, cfg.in_channels)
        self.global_sa = GlobalSetAbstraction(level_channels[-1], list(cfg.item_global))
        coarse = cfg.item_global[-1]
        self.global_out = linear_bn_relu(coarse, cfg.fg, bias=True)
        self.fp = nn.ModuleList()
        for depth, widths in zip(range(len(cfg.item_sa), -1, -1), cfg.item_fp):
            self.fp.append(FeaturePropagation(coarse, level_channels[depth], list(widths)))
            coarse = widths[-1]
        self.out = linear_bn_relu(coarse, cfg.f2)

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor) -> ItemEncoding:
        levels, first_idx = abstract(self.sa, xyz, feats)
        bottleneck = self.global_sa(*levels[-1]).unsqueeze(1)
        up, up_xyz = bottleneck, torch.zeros_like(xyz[:, :1])
        # Kernel points: a prefix of the first layer's farthest point sample, itself such a sample.
        kidx = first_idx[:, : self.kernel_points]
        kxyz, kfeats = gather_points(xyz, kidx), gather_points(feats, kidx)
        targets = [(lvl_xyz, lvl_f) for lvl_xyz, lvl_f in levels[1:]][::-1] + [(kxyz, kfeats)]
        for fp, (t_xyz, t_f) in zip(self.fp, targets):
            up = fp(t_xyz, up_xyz, up, t_f)
            up_xyz = t_xyz
        return ItemEncoding(kxyz, self.out(up), self.global_out(bottleneck.squeeze(1)))


def yaw_rotate(xyz: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Turn points (B, K, 3) about z by each yaw (B, Q) -> (B, Q, K, 3)."""
    c, s = torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]
    x, y, z = xyz[:, None, :, 0], xyz[:, None, :, 1], xyz[:, None, :, 2]
    return torch.stack([c * x - s * y, s * x + c * y, z.expand_as(c * x)], -1)


class AffordanceNet(nn.Module):
    """Scores placements of an item at query scene points: one logit per (query point, yaw)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.config = cfg
        self.scene = SceneBackbone(cfg)
        self.item = ItemBackbone(cfg)
        h0 = cfg.kernel_widths[0]
        self.kernel_scene = nn.Linear(cfg.f1, h0, bias=False)
        self.kernel_item = nn.Linear(cfg.f2, h0, bias=False)
        self.kernel_offset = nn.Linear(3, h0, bias=False)
        self.kernel_query = nn.Linear(3, h0, bias=False) if cfg.kernel_query else None
        self.kernel_tail = mlp_tail(list(cfg.kernel_widths))
        self.critic = nn.Sequential(
            nn.Linear(cfg.f1 + cfg.fg + cfg.f3, cfg.critic_hidden),
            nn.LeakyReLU(0.01),
            nn.Linear(cfg.critic_hidden, 2 if cfg.factored else 1),
        )
        self.semantic_scene = scene_head(cfg.f1) if cfg.semantic_aux else None
        self.semantic_item = item_head(cfg.fg) if cfg.semantic_aux else None

    def encode_scene(self, xyz: torch.Tensor, feats: torch.Tensor) -> tuple[SceneEncoding, torch.Tensor]:
        """Backbone pass; returns the encoding and F_S at the first-level centres (the kernel's support)."""
        enc = self.scene.encode(xyz, feats)
        support = self.scene.point_features(enc, enc.l1_xyz, gather_points(feats, enc.l1_idx))
        return enc, support

    def score(
        self,
        enc: SceneEncoding,
        support_feats: torch.Tensor,
        item: ItemEncoding,
        query_xyz: torch.Tensor,
        query_feats: torch.Tensor,
        yaw: torch.Tensor,
        parts: bool = False,
    ) -> torch.Tensor:
        """Logits (B, Q) for the item at query points (B, Q, 3) with input features (B, Q, C), turned
        by yaw (B, Q); ``parts``: the critic's raw outputs (B, Q, 1 or 2) instead (training of a
        factored model)."""
        b, q = query_xyz.shape[:2]
        fs_query = self.scene.point_features(enc, query_xyz, query_feats)
        offsets = yaw_rotate(item.kernel_xyz, yaw)  # (B, Q, K, 3)
        k = offsets.shape[2]
        positions = (query_xyz.unsqueeze(2) + offsets).reshape(b, q * k, 3)
        h = self.read_scene(positions, enc.l1_xyz, self.kernel_scene(support_feats)).reshape(b, q, k, -1)
        h = h + self.kernel_item(item.kernel_feats).unsqueeze(1) + self.kernel_offset(offsets)
        if self.kernel_query is not None:
            h = h + self.kernel_query(query_xyz).unsqueeze(2)
        f_so = max_pool(self.kernel_tail(h), 2)
        f_g = item.global_feat.unsqueeze(1).expand(-1, q, -1)
        out = self.critic(torch.cat([fs_query, f_g, f_so], -1))
        return out if parts else score_logit(out)

    def read_scene(
        self, positions: torch.Tensor, centres: torch.Tensor, values: torch.Tensor
    ) -> torch.Tensor:
        """Centre values (B, L, C) at the kernel's positions (B, P, 3): (B, P, C), through the
        lattice or by the exact three nearest centres."""
        if self.config.kernel_lattice > 0:
            return lattice_read(positions, centres, self.config.kernel_lattice).read(values)
        return interpolate(values, *three_nn_weights(positions, centres))

    def score_yaws(
        self,
        enc: SceneEncoding,
        support_feats: torch.Tensor,
        item: ItemEncoding,
        query_xyz: torch.Tensor,
        query_feats: torch.Tensor,
        yaws: tuple[float, ...],
    ) -> torch.Tensor:
        """Logits (Y, B, Q): `score` with every query point at each yaw in turn (dense inference).

        The yaw-independent parts (F_S at the queries, the kernel's scene and item terms) are
        computed once for all yaws (and a lattice read, whose node search is over every yaw's
        positions at once); each yaw costs the 3-NN search of its kernel positions (exact read)
        and the kernel MLP, run block by block (`head_block`, the part torch.compile is given); the
        critic runs once per yaw on all queries.
        """
        b, q = query_xyz.shape[:2]
        fs_query = self.scene.point_features(enc, query_xyz, query_feats)
        scene_term = self.kernel_scene(support_feats)  # (B, L, h0)
        item_term = self.kernel_item(item.kernel_feats).unsqueeze(1)  # (B, 1, K, h0)
        f_g = item.global_feat.unsqueeze(1).expand(-1, q, -1)
        # (B, Q, 1, h0): the same for every kernel point and yaw
        query_term = None if self.kernel_query is None else self.kernel_query(query_xyz).unsqueeze(2)
        fused = not (self.training or torch.is_grad_enabled())
        if fused:
            # Eval: the batch norms fold into the linear layers, and the first one (with the
            # per-kernel-point terms) into one embedding_bag: each kernel point's bag is its scene
            # rows (three neighbours or eight lattice corners, with their weights) plus its own
            # constant row (weight 1).
            (scale0, shift0), layers = cached_fold(self.kernel_tail)
            query_term = None if query_term is None else query_term * scale0
        # Both reads index flat rows: the batch's scene rows (B * L) or the lattice's node table.
        scene_rows = (scene_term * scale0 if fused else scene_term).reshape(-1, scene_term.shape[-1])
        turned = [
            yaw_rotate(item.kernel_xyz, torch.full((b, 1), float(yaw), device=query_xyz.device))
            for yaw in yaws
        ]
        k = turned[0].shape[2]
        positions = [(query_xyz.unsqueeze(2) + offsets).reshape(b, q * k, 3) for offsets in turned]
        shared = None
        if self.config.kernel_lattice > 0:
            # One lattice read for every yaw: nodes are anchored to the frame, so each yaw reads
            # exactly what it would alone, and the node search and node table are done once.
            shared = lattice_read(torch.cat(positions, 1), enc.l1_xyz, self.config.kernel_lattice)
            node_rows = shared.nodes(scene_rows)
        out = []
        for y, offsets in enumerate(turned):
            kernel_term = item_term + self.kernel_offset(offsets)  # (B, 1, K, h0): same for every query
            if shared is not None:
                span = slice(y * q * k, (y + 1) * q * k)
                rows, idx, w = node_rows, shared.corner_idx[:, span], shared.corner_w[:, span]
            else:
                idx, w = three_nn_weights(positions[y], enc.l1_xyz)
                per_scene = scene_term.shape[1]
                rows, idx = scene_rows, idx + (torch.arange(b, device=idx.device) * per_scene).view(b, 1, 1)
            idx, w = idx.reshape(b, q, k, -1), w.reshape(b, q, k, -1)
            if fused:
                table = torch.cat([rows, (kernel_term * scale0 + shift0).reshape(-1, scale0.shape[0])])
                bags, weights = kernel_bags(idx, w, len(rows))
            blocks, step = [], max(1, HEAD_BLOCK_ROWS // k)
            for s in range(0, q, step):
                e = min(s + step, q)
                if fused:
                    h = F.embedding_bag(
                        bags[:, s:e].reshape(-1, bags.shape[-1]),
                        table,
                        per_sample_weights=weights[:, s:e].reshape(-1, bags.shape[-1]),
                        mode="sum",
                    ).view(b, e - s, k, -1)
                    if query_term is not None:
                        h = h + query_term[:, s:e]
                    blocks.append(self.head_block(h, layers))
                else:
                    nb = idx.shape[-1]
                    h = weighted_rows(rows, idx[:, s:e].reshape(-1, nb), w[:, s:e].reshape(-1, nb))
                    h = h.reshape(b, e - s, k, -1) + kernel_term
                    if query_term is not None:
                        h = h + query_term[:, s:e]
                    blocks.append(max_pool(run_tail(self.kernel_tail, h), 2))
            # The critic once per yaw, on every query's pooled kernel feature (B, Q, f3).
            out.append(score_logit(self.critic(torch.cat([fs_query, f_g, torch.cat(blocks, 1)], -1))))
        return torch.stack(out)

    def head_block(self, h: torch.Tensor, layers: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
        """The pooled kernel features F_SO (B, q, f3) of a block of queries from the kernel MLP's
        first pre-activation h (B, q, K, h0) and its folded layers: the dense tensor work of the
        kernel head (ReLU, MLP, max pool over the kernel), and what `compile=True` hands to
        torch.compile."""
        return run_folded(h.relu_(), layers).amax(2)

    def forward(
        self,
        scene_xyz: torch.Tensor,
        scene_feats: torch.Tensor,
        item_xyz: torch.Tensor,
        item_feats: torch.Tensor,
        query_xyz: torch.Tensor,
        query_feats: torch.Tensor,
        yaw: torch.Tensor,
        parts: bool = False,
        semantic: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, SemanticOutputs]:
        """`score`'s logits (or parts); with ``semantic`` (a model with semantic_aux, training) also
        the auxiliary heads' outputs."""
        enc, support = self.encode_scene(scene_xyz, scene_feats)
        item = self.item(item_xyz, item_feats)
        out = self.score(enc, support, item, query_xyz, query_feats, yaw, parts)
        if not semantic:
            return out
        if self.semantic_scene is None or self.semantic_item is None:
            raise ValueError("semantic outputs need a model with semantic_aux")
        heads = SemanticOutputs(
            self.semantic_scene(support), self.semantic_item(item.global_feat), enc.l1_idx, enc.l1_xyz
        )
        return out, heads


def score_logit(critic_out: torch.Tensor) -> torch.Tensor:
    """The placement logit (...) from the critic's output (..., 1 or 2). Two outputs are a stability
    and a plausibility logit; the score is the logit of the product of their probabilities,
    log p - log(1 - p) with log p = log sigmoid(a) + log sigmoid(b), kept finite where both are
    certain."""
    if critic_out.shape[-1] == 1:
        return critic_out.squeeze(-1)
    log_p = (F.logsigmoid(critic_out[..., 0]) + F.logsigmoid(critic_out[..., 1])).clamp(max=-1e-7)
    return log_p - torch.log(-torch.expm1(log_p))


def kernel_bags(idx: torch.Tensor, w: torch.Tensor, constants_at: int) -> tuple[torch.Tensor, torch.Tensor]:
    """embedding_bag indices and weights (B, Q, K, n + 1) over [scene rows; constants (B * K)]:
    each kernel point's n rows of the flat scene table (three neighbours, or lattice corners),
    then its constant row."""
    b, q, k, _ = idx.shape
    batch = torch.arange(b, device=idx.device).view(b, 1, 1, 1)
    const = constants_at + batch * k + torch.arange(k, device=idx.device).view(1, 1, k, 1)
    const = const.expand(b, q, k, 1)
    return torch.cat([idx, const], -1), torch.cat([w, torch.ones_like(w[..., :1])], -1)


def with_kernel_lattice(model: AffordanceNet, spacing: float) -> AffordanceNet:
    """The same weights with the kernel reading its scene through a lattice of this spacing (m;
    0: the exact three-nearest read), in eval mode: the read is not a weight, so a network trained
    with one read can be run, validated and shipped with the other."""
    other = AffordanceNet(replace(model.config, kernel_lattice=spacing))
    other.load_state_dict(model.state_dict())
    return other.eval()


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def head_macs(cfg: ModelConfig) -> int:
    """Multiply-accumulates of the kernel head for one yaw over all query points (for sizing)."""
    w = cfg.kernel_widths
    per_point = sum(a * b for a, b in zip(w[:-1], w[1:])) + 3 * w[0]
    return cfg.query_points * cfg.kernel_points * per_point + cfg.query_points * (
        (cfg.f1 + cfg.fg + cfg.f3) * cfg.critic_hidden + cfg.critic_hidden
    )
