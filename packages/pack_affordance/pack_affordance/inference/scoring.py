"""Scoring received (scene, item) cloud pairs: the ROS-free core of the affordance node.

The node decodes PointCloud2 messages into ``ReceivedCloud``s and asks this module two questions:
is this pair fit to score (frames, sizes, colours, non-finite points, stamp order), and what are
the best placements. Every refusal is a sentence naming the problem, which the node logs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from pack_affordance.inference import defaults
from pack_affordance.inference.box_fit import check_box_turns
from pack_affordance.inference.heatmap import Heatmap
from pack_affordance.inference.predictor import AffordancePredictor, subsample
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.names import BOX_FRAME, ITEM_FRAME
from pack_msgs_py.payloads import AffordancePrediction
from pack_msgs_py.pointcloud2 import Cloud


@dataclass(frozen=True)
class ScoringConfig:
    """What the node's parameters set; defaults are the ones the shipped models were checked with."""

    yaws_deg: tuple[float, ...] = defaults.YAWS_DEG
    top_k: int = defaults.TOP_K
    min_distance: float = defaults.MIN_DISTANCE
    scene_points: int = defaults.SCENE_POINTS  # larger scene clouds are subsampled (seeded); 0 = use all
    item_points: int = defaults.ITEM_POINTS
    scene_frame: str = BOX_FRAME
    item_frame: str = ITEM_FRAME
    item_must_follow_scene: bool = True
    min_points: int = 256
    max_invalid_fraction: float = 0.5
    seed: int = 0
    box: BoxSpec = field(default_factory=BoxSpec)  # scene points must lie in (or near) this box
    box_margin: float = 0.05  # m around the box (and above the rim, up to one box height)
    max_outside_fraction: float = 0.5  # scene clouds with more points outside are refused
    min_extent: float = 0.01  # m: a cloud spanning less than this in x and y is degenerate
    keep_inside_walls: bool = (
        defaults.KEEP_INSIDE_WALLS
    )  # score 0 where the item's footprint would cross the box's walls
    wall_margin: float = defaults.WALL_MARGIN  # m the footprint keeps from the walls (keep_inside_walls)
    box_turns: int = (
        defaults.BOX_TURNS
    )  # 2 or 4: average over the box's half (quarter) turns (box_fit.BOX_TURNS)

    def __post_init__(self) -> None:
        if not self.yaws_deg or not all(math.isfinite(y) for y in self.yaws_deg):
            raise ValueError(f"yaws_deg must be one or more finite angles, got {self.yaws_deg}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {self.top_k}")
        if self.scene_points < 0 or self.item_points < 0 or self.min_points < 1:
            raise ValueError("point counts must be >= 0 (min_points >= 1)")
        if not 0.0 <= self.max_invalid_fraction <= 1.0:
            raise ValueError(f"max_invalid_fraction must be in [0, 1], got {self.max_invalid_fraction}")
        if not 0.0 <= self.max_outside_fraction <= 1.0:
            raise ValueError(f"max_outside_fraction must be in [0, 1], got {self.max_outside_fraction}")
        if not (math.isfinite(self.box_margin) and self.box_margin >= 0 and self.min_extent >= 0):
            raise ValueError("box_margin and min_extent must be finite distances >= 0 m")
        half = min(self.box.half_x, self.box.half_y)
        if not (math.isfinite(self.wall_margin) and 0 <= self.wall_margin < half):
            raise ValueError(f"wall_margin must be a distance in [0, {half}) m, got {self.wall_margin}")
        check_box_turns(self.box_turns, self.box)


@dataclass(frozen=True)
class ReceivedCloud:
    """A decoded cloud (finite points only) with what the decoder dropped and its stamp in seconds."""

    cloud: Cloud
    received_points: int  # width * height of the message, finite or not
    stamp: float

    @property
    def invalid_points(self) -> int:
        return self.received_points - len(self.cloud)


def cloud_problem(
    received: ReceivedCloud, what: str, frame: str, need_rgb: bool, config: ScoringConfig
) -> str | None:
    """Why this cloud cannot be scored, or None."""
    c = received.cloud
    if frame and c.frame_id != frame:
        return f"{what} cloud is in frame {c.frame_id!r}, expected {frame!r}"
    if received.received_points == 0:
        return f"{what} cloud is empty"
    bad = received.invalid_points
    if bad and bad / received.received_points > config.max_invalid_fraction:
        return (
            f"{what} cloud has {bad} of {received.received_points} points NaN or infinite "
            f"(more than {config.max_invalid_fraction:.0%})"
        )
    if len(c) < config.min_points:
        return f"{what} cloud has only {len(c)} finite points (min_points {config.min_points})"
    if need_rgb and c.rgb is None:
        return f"{what} cloud has no rgb field, and this model uses xyz + rgb"
    extent = np.ptp(c.xyz[:, :2], axis=0)
    if float(extent.max()) < config.min_extent:
        return (
            f"{what} cloud spans only {1000 * float(extent.max()):.1f} mm in x and y "
            f"(min_extent {1000 * config.min_extent:.0f} mm): its points are (nearly) all the same"
        )
    return None


def outside_box_problem(received: ReceivedCloud, config: ScoringConfig) -> str | None:
    """Why a scene cloud is not a cloud of this box (most points far outside it), or None: like a
    wrong frame, such a cloud would give placements that mean nothing."""
    b, m, xyz = config.box, config.box_margin, received.cloud.xyz
    inside = (
        (np.abs(xyz[:, 0]) <= b.half_x + m)
        & (np.abs(xyz[:, 1]) <= b.half_y + m)
        & (xyz[:, 2] >= -b.floor - m)
        & (xyz[:, 2] <= 2 * b.inner_z + m)
    )
    outside = 1.0 - float(inside.mean())
    if outside > config.max_outside_fraction:
        return (
            f"scene cloud has {100 * outside:.0f} % of its points outside the "
            f"{b.inner_x:.2f} x {b.inner_y:.2f} x {b.inner_z:.2f} m box (margin {m:.2f} m; "
            f"max_outside_fraction {config.max_outside_fraction:.0%}): is it in the box frame, in metres?"
        )
    return None


def pair_problem(scene: ReceivedCloud, item: ReceivedCloud, config: ScoringConfig) -> str | None:
    """Why this pair should not be scored (the item presented before the scene last changed), or None."""
    if config.item_must_follow_scene and item.stamp < scene.stamp:
        return (
            f"item cloud ({item.stamp:.3f} s) is older than the scene cloud ({scene.stamp:.3f} s): "
            "waiting for the next item"
        )
    return None


@dataclass
class ScoredPair:
    heatmap: Heatmap
    scene_rgb: np.ndarray | None  # colours of heatmap.xyz
    prediction: AffordancePrediction


class PlacementScorer:
    """An AffordancePredictor with the node's input rules and output shape."""

    def __init__(self, predictor: AffordancePredictor, config: ScoringConfig, checkpoint: str = ""):
        self.predictor, self.config = predictor, config
        self.checkpoint = checkpoint or str(predictor.path)
        self.need_rgb = predictor.features == "xyzrgb"

    def problem(self, scene: ReceivedCloud, item: ReceivedCloud) -> str | None:
        cfg = self.config
        return (
            cloud_problem(scene, "scene", cfg.scene_frame, self.need_rgb, cfg)
            or outside_box_problem(scene, cfg)
            or cloud_problem(item, "item", cfg.item_frame, self.need_rgb, cfg)
            or pair_problem(scene, item, cfg)
        )

    def score(self, scene: ReceivedCloud, item: ReceivedCloud) -> ScoredPair:
        """Score the pair (check ``problem`` first); deterministic for the configured seed."""
        cfg = self.config
        t = time.perf_counter()
        rng = np.random.default_rng(cfg.seed)
        s, i = scene.cloud, item.cloud
        sp = subsample(len(s), cfg.scene_points or len(s), rng)
        # The item's own generator: its subset (and so its cached encoding) must not depend on the
        # scene's size.
        ip = subsample(len(i), cfg.item_points or len(i), np.random.default_rng([cfg.seed, 1]))
        scene_rgb = s.rgb[sp] if s.rgb is not None else None
        heatmap = self.predictor.predict(
            s.xyz[sp],
            scene_rgb if self.need_rgb else None,
            i.xyz[ip],
            i.rgb[ip] if (self.need_rgb and i.rgb is not None) else None,
            tuple(math.radians(y) for y in cfg.yaws_deg),
            seed=cfg.seed,
            box=cfg.box if cfg.keep_inside_walls else None,
            wall_margin=cfg.wall_margin,
            box_turns=cfg.box_turns,
        )
        candidates = heatmap.candidates(cfg.top_k, cfg.min_distance)
        prediction = AffordancePrediction(
            scene_stamp=scene.stamp,
            item_stamp=item.stamp,
            frame_id=s.frame_id,
            candidates=candidates,
            scene_points=len(sp),
            item_points=len(ip),
            checkpoint=self.checkpoint,
            seconds=time.perf_counter() - t,
        )
        return ScoredPair(heatmap, scene_rgb, prediction)
