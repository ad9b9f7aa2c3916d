"""Scene generation after thesis section 2.2: fill the box with 1-5 items the way a person would.

Semantic mode (the developed model's data): stackable items first; the first item goes into a
corner; a stackable item goes on top of the same item type if one is in the box; otherwise an item
goes next to items of its own hard/soft class, or, when only the other class is present, as far from
them as possible. A soft item that finds no floor space may rest on a hard stackable item.
Random mode (the O2O-Afford baseline's data): every item is dropped at a uniformly random position.
Each item is dropped with the same physical placement a trial uses and the world settles in between,
so later decisions see where earlier items really came to rest. Deterministic from the generator.
Order mode: the rule planner packs the items in the order given (an order's first items, as a
packer meets them), without sorting stackable items first.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from pack_msgs_py.poses import wxyz_to_yaw
from pack_sim.assets.catalogue import TRAINING_ITEMS, ItemSpec, family_of
from pack_sim.geometry import footprint_half_extents
from pack_sim.world import PackingWorld, PlacedItem

SceneMode = Literal["semantic", "random", "order"]
SCENE_MODES = ("semantic", "random", "order")
OTHER_CLASS_GAP = 0.025
"""The planner keeps this footprint gap from other-class items (the rule asks for 0.02 m)."""
ROUND_SHAPES = ("sphere", "ellipsoid", "pear", "strawberry")


@dataclass(frozen=True)
class ScenePlacement:
    """How one scene item was placed: the rule applied, the drop position, where it came to rest."""

    name: str
    instance: str
    rule: str  # corner | stack_same | near_same | far_from_other | on_hard_stackable | random | skipped
    x: float
    y: float
    yaw: float
    rest_position: tuple[float, float, float] | None


@dataclass
class GeneratedScene:
    seed: int | None
    mode: SceneMode
    placements: list[ScenePlacement]
    settled: bool

    def to_dict(self) -> dict:
        return {
            "seed": self.seed,
            "mode": self.mode,
            "settled": self.settled,
            "placements": [asdict(p) for p in self.placements],
        }


def sample_scene_items(
    rng: np.random.Generator, pool: tuple[str, ...] = TRAINING_ITEMS, min_items: int = 1, max_items: int = 5
) -> list[str]:
    """1-5 items drawn uniformly (with replacement) from the pool."""
    n = int(rng.integers(min_items, max_items + 1))
    return [str(pool[i]) for i in rng.integers(0, len(pool), n)]


def footprint_rect(center: np.ndarray, size: tuple[float, float, float], yaw: float) -> np.ndarray:
    """Axis-aligned xy bounds (x0, y0, x1, y1) of an item's footprint rotated by yaw."""
    hx, hy = footprint_half_extents(size, yaw)
    return np.array([center[0] - hx, center[1] - hy, center[0] + hx, center[1] + hy])


def placed_rect(placed: PlacedItem) -> np.ndarray:
    """Axis-aligned xy bounds of a placed item, from its bounding box corners at its current pose."""
    sx, sy, sz = placed.spec.size
    corners = np.array([[x, y, z] for x in (-sx / 2, sx / 2) for y in (-sy / 2, sy / 2) for z in (0, sz)])
    pose = placed.pose.to_transformation_matrix()
    xy = (corners @ pose[:3, :3].T + pose[:3, 3])[:, :2]
    return np.concatenate([xy.min(0), xy.max(0)])


class ScenePlanner:
    """Chooses drop positions for scene items by the thesis's rules, on a grid over the floor."""

    def __init__(
        self,
        world: PackingWorld,
        rng: np.random.Generator,
        grid_step: float = 0.005,
        wall_margin: float = 0.004,
        gap: float = 0.006,
        near_tolerance: float = 0.01,
    ) -> None:
        self.world = world
        self.rng = rng
        self.wall_margin = wall_margin
        self.gap = gap
        self.near_tolerance = near_tolerance
        b = world.box
        xs = np.arange(-b.half_x, b.half_x + 1e-9, grid_step)
        ys = np.arange(-b.half_y, b.half_y + 1e-9, grid_step)
        gx, gy = np.meshgrid(xs, ys)
        self.grid = np.stack([gx.ravel(), gy.ravel()], 1)

    def yaw_choices(self, spec: ItemSpec) -> list[float]:
        if spec.shape in ROUND_SHAPES:
            return [float(self.rng.uniform(0, 2 * np.pi))]
        return [0.0, np.pi / 2] if self.rng.random() < 0.5 else [np.pi / 2, 0.0]

    def free_positions(self, spec: ItemSpec, yaw: float) -> np.ndarray:
        """Grid points where the footprint fits between the walls without touching a placed item."""
        rect = footprint_rect(np.zeros(2), spec.size, yaw)
        hx, hy = rect[2], rect[3]
        b = self.world.box
        pts = self.grid
        ok = (np.abs(pts[:, 0]) <= b.half_x - hx - self.wall_margin) & (
            np.abs(pts[:, 1]) <= b.half_y - hy - self.wall_margin
        )
        for placed in self.world.items.values():
            r = placed_rect(placed)
            overlap = (
                (pts[:, 0] - hx < r[2] + self.gap)
                & (pts[:, 0] + hx > r[0] - self.gap)
                & (pts[:, 1] - hy < r[3] + self.gap)
                & (pts[:, 1] + hy > r[1] - self.gap)
            )
            ok &= ~overlap
        return pts[ok]

    def clear_of_other_class(self, pts: np.ndarray, spec: ItemSpec, yaw: float) -> np.ndarray:
        """Which positions keep OTHER_CLASS_GAP between the footprint and every other-class item."""
        rect = footprint_rect(np.zeros(2), spec.size, yaw)
        hx, hy = rect[2], rect[3]
        ok = np.ones(len(pts), bool)
        for placed in self.world.items.values():
            if placed.spec.hard == spec.hard:
                continue
            r = placed_rect(placed)
            g = OTHER_CLASS_GAP
            ok &= ~(
                (pts[:, 0] - hx < r[2] + g)
                & (pts[:, 0] + hx > r[0] - g)
                & (pts[:, 1] - hy < r[3] + g)
                & (pts[:, 1] + hy > r[1] - g)
            )
        return ok

    def _pick_best(self, candidates: np.ndarray, score: np.ndarray) -> np.ndarray:
        """A random one among the candidates within near_tolerance of the best (lowest) score."""
        good = np.flatnonzero(score <= score.min() + self.near_tolerance)
        return candidates[good[self.rng.integers(len(good))]]

    def free_top(self, placed: PlacedItem) -> bool:
        """Nothing is resting on this item (no other item's bottom near its top within its footprint)."""
        r = placed_rect(placed)
        top = placed.position[2] + placed.spec.height
        for other in self.world.items.values():
            if other is placed:
                continue
            c = other.position
            if r[0] <= c[0] <= r[2] and r[1] <= c[1] <= r[3] and abs(c[2] - top) < 0.02:
                return False
        return True

    def plan(self, spec: ItemSpec) -> tuple[str, float, float, float]:
        """(rule, x, y, yaw) for the next semantic placement, rule 'skipped' when nothing fits."""
        placed = list(self.world.items.values())
        if not placed:
            return self.corner(spec)
        if spec.stackable:
            same = [p for p in placed if family_of(p.spec.name) == family_of(spec.name) and self.free_top(p)]
            if same:
                base = same[int(self.rng.integers(len(same)))]
                jitter = self.rng.uniform(-0.005, 0.005, 2)
                yaw = wxyz_to_yaw(base.quaternion_wxyz)
                x, y = self.clamp_inside(spec, yaw, base.position[:2] + jitter)
                return "stack_same", x, y, yaw
        same_class = np.array([p.position[:2] for p in placed if p.spec.hard == spec.hard]).reshape(-1, 2)
        other = np.array([p.position[:2] for p in placed if p.spec.hard != spec.hard]).reshape(-1, 2)
        for yaw in self.yaw_choices(spec):
            cand = self.free_positions(spec, yaw)
            if len(cand) == 0:
                continue
            if len(same_class):
                clear = self.clear_of_other_class(cand, spec, yaw)
                if clear.any():
                    cand = cand[clear]
                d_same = np.linalg.norm(cand[:, None] - same_class[None], axis=2).min(1)
                x, y = self._pick_best(cand, d_same)
                return "near_same", float(x), float(y), yaw
            d_other = np.linalg.norm(cand[:, None] - other[None], axis=2).min(1)
            x, y = self._pick_best(cand, -d_other)
            return "far_from_other", float(x), float(y), yaw
        if not spec.hard:
            hard_stackable = [p for p in placed if p.spec.hard and p.spec.stackable and self.free_top(p)]
            if hard_stackable:
                base = hard_stackable[int(self.rng.integers(len(hard_stackable)))]
                return (
                    "on_hard_stackable",
                    float(base.position[0]),
                    float(base.position[1]),
                    wxyz_to_yaw(base.quaternion_wxyz),
                )
        return "skipped", 0.0, 0.0, 0.0

    def clamp_inside(self, spec: ItemSpec, yaw: float, xy: np.ndarray) -> tuple[float, float]:
        """Move a position just enough that the item's footprint stays clear of the walls."""
        rect = footprint_rect(np.zeros(2), spec.size, yaw)
        b = self.world.box
        lim = np.array([b.half_x - rect[2], b.half_y - rect[3]]) - self.wall_margin
        x, y = np.clip(xy, -lim, lim)
        return float(x), float(y)

    def corner(self, spec: ItemSpec) -> tuple[str, float, float, float]:
        yaw = self.yaw_choices(spec)[0]
        rect = footprint_rect(np.zeros(2), spec.size, yaw)
        sx, sy = self.rng.choice([-1.0, 1.0], 2)
        b = self.world.box
        x = sx * (b.half_x - rect[2] - self.wall_margin)
        y = sy * (b.half_y - rect[3] - self.wall_margin)
        return "corner", float(x), float(y), yaw

    def random_position(self, spec: ItemSpec) -> tuple[str, float, float, float]:
        """Uniform over positions whose footprint lies inside the walls (items may land on others)."""
        yaw = float(self.rng.uniform(0, 2 * np.pi))
        rect = footprint_rect(np.zeros(2), spec.size, yaw)
        b = self.world.box
        x = self.rng.uniform(-(b.half_x - rect[2] - self.wall_margin), b.half_x - rect[2] - self.wall_margin)
        y = self.rng.uniform(-(b.half_y - rect[3] - self.wall_margin), b.half_y - rect[3] - self.wall_margin)
        return "random", float(x), float(y), yaw


def drop_item(
    world: PackingWorld,
    name: str,
    x: float,
    y: float,
    yaw: float,
    gap: float = 0.005,
    settle_time: float = 2.0,
) -> tuple[PlacedItem, bool]:
    """Drop an item straight down onto whatever is under its footprint and let the world settle."""
    spec = world.library.spec(name)
    z, _below = world.footprint_height(spec.size, x, y, yaw)
    placed = world.add_item(name, (x, y, z + gap), yaw)
    at_rest, _t = world.settle(settle_time)
    return placed, at_rest


def build_scene(
    world: PackingWorld,
    items: list[str],
    rng: np.random.Generator,
    mode: SceneMode = "semantic",
    seed: int | None = None,
) -> GeneratedScene:
    """Place `items` into an empty world by the thesis's rules (or randomly) and settle it."""
    if world.items:
        raise ValueError("build_scene expects a world without items; call world.clear_items() first")
    if mode not in SCENE_MODES:
        raise ValueError(f"unknown scene mode {mode!r}; use one of {', '.join(SCENE_MODES)}")
    specs = [world.library.spec(n) for n in items]  # raises UnknownItemError early
    if mode == "semantic":
        specs.sort(key=lambda s: not s.stackable)  # stackable first, stable order otherwise
    planner = ScenePlanner(world, rng)
    placements: list[ScenePlacement] = []
    settled = True
    for spec in specs:
        rule, x, y, yaw = planner.random_position(spec) if mode == "random" else planner.plan(spec)
        if rule == "skipped":
            placements.append(ScenePlacement(spec.name, "", rule, x, y, yaw, None))
            continue
        placed, at_rest = drop_item(world, spec.name, x, y, yaw)
        settled &= at_rest
        placements.append(
            ScenePlacement(
                spec.name, placed.instance, rule, x, y, yaw, tuple(float(v) for v in placed.position)
            )
        )
    at_rest, _t = world.settle(3.0)
    return GeneratedScene(seed, mode, placements, settled and at_rest)


def generate_scene(
    world: PackingWorld,
    seed: int,
    mode: SceneMode = "semantic",
    pool: tuple[str, ...] = TRAINING_ITEMS,
    items: list[str] | None = None,
) -> GeneratedScene:
    """A scene from a seed: sample 1-5 items from the pool (unless given) and build it."""
    rng = np.random.default_rng(seed)
    chosen = list(items) if items is not None else sample_scene_items(rng, pool)
    world.clear_items()
    return build_scene(world, chosen, rng, mode, seed)
