"""The box's physics twin: where the cell tries a candidate before the robot moves.

A SAPIEN physics world (``pack_sim.world.PackingWorld``, no renderer) built from what a real cell
has, and nothing else: the latest scene cloud in the box frame, the cell's own record of the box
(``BoxRecord``: the items a reset it commanded put in, by name, and the items it released since,
with the pose it released each at) and the catalogue (each item's mesh and labels). It never reads
a simulator's state, so the same code runs beside a real camera.

Building it: each recorded item is located in the cloud (``pack_perception.item_registration``).
A released item starts where the twin itself lets it come to rest from its release pose, refined
against the cloud; one that moved away from there (rolled: the camera sees past where it was) and
every reset item, whose pose the record does not hold, is searched for among the points nothing
located so far explains. One whose top is hidden under an item released onto it stays where it is.
What the record does not explain at all (an item put in by hand, a crumpled bag) becomes static
geometry built from the cloud: a height field of 1 cm columns, named ``unknown``.

Unknown geometry has no class the rule could use, so the twin keeps the rule's clearance from an
item of the other class from it (``RuleConfig.other_class_clearance``) and never lets an item rest on it:
a candidate that touches it, rests on it or comes closer than that is rejected (clause
``unknown``). The network's semantic scene head could give it a class, but a wrong class there
would let the twin accept what the rule forbids; being conservative costs only a candidate.

Checking a candidate drops the acting item there in the twin (``pack_sim.trial.run_trial``, which
restores the world afterwards, so one twin serves every candidate of a step) and judges where it
came to rest with the rule the evaluation uses (``pack_cell.judgement.judge_placement``, on the
twin's located items): stable, plausible, and the clause that decided.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import sapien

from pack_cell.box_record import BoxRecord
from pack_cell.judgement import judge_placement
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.poses import wxyz_to_yaw
from pack_msgs_py.sensing import ITEM_POINTS
from pack_perception.item_registration import (
    ItemPose,
    Registration,
    agreement,
    explained,
    place,
    register_item,
    search_item,
    seen_through,
)
from pack_sim.assets.item_cloud import item_cloud
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.geometry import footprint_corners, outside_reason
from pack_sim.plausibility import RuleConfig, SceneItem
from pack_sim.trial import TrialOutcome, run_trial
from pack_sim.world import PackingWorld

UNKNOWN = "unknown"
"""The name of static geometry the record does not explain (its contacts say ``unknown``)."""


@dataclass(frozen=True)
class TwinConfig:
    """How the twin reads the cloud."""

    register_distance: float = 0.02  # m: ICP correspondences farther than this are ignored
    min_fitness: float = 0.95  # a release that fits the cloud worse than this may have moved ...
    moved_seen_through: float = 0.3  # ... if the camera sees past this share of its footprint
    min_search_fitness: float = 0.6  # a reset item no place fits better than this is left out
    explained_distance: float = 0.012  # m: scene points this close to a located item are its own
    unknown_cell: float = 0.01  # m: side of the height field's columns
    unknown_min_height: float = 0.012  # m above the floor: lower unexplained points are the floor
    unknown_min_points: int = 4  # a column needs this many unexplained points (flying pixels are fewer)
    model_points: int = 2000  # points of each item's model cloud used for registration
    clearance: float = RuleConfig().other_class_clearance  # m kept from unknown geometry


@dataclass(frozen=True)
class Located:
    """One recorded item where the twin put it."""

    instance: str
    name: str
    pose: ItemPose
    fitness: float  # share of its visible model points with a scene point near
    how: str  # "release" (refined from its release), "known" (from an earlier twin), "covered" (kept
    # where it was: an item released onto it hides it), "search"
    # (moved away: found again among the unexplained points), "reset" (searched for by name)


@dataclass(frozen=True)
class TwinVerdict:
    """The twin's judgement of one candidate."""

    x: float
    y: float
    yaw: float
    accepted: bool  # stable, plausible and clear of unknown geometry
    stable: bool
    plausible: bool
    clause: str  # the rule's deciding clause, "unstable", "outside_box" or "unknown"
    reason: str
    final_position: tuple[float, float, float]
    seconds: float


@dataclass
class BoxTwin:
    """A built twin: its world (items at their located poses, settled), what it located, and the
    unknown columns. ``check`` a candidate as often as needed: every check restores the world."""

    world: PackingWorld
    located: list[Located]
    unknown_columns: np.ndarray  # (m, 3): x, y of each column's centre and its top z
    config: TwinConfig
    build_s: float
    scene_items: list[SceneItem] = field(default_factory=list)
    unlocated: list[str] = field(default_factory=list)  # reset items left out: no place fits them

    @classmethod
    def build(
        cls,
        scene_xyz: np.ndarray,
        record: BoxRecord,
        library: ItemLibrary,
        box: BoxSpec,
        config: TwinConfig = TwinConfig(),  # noqa: B008 - frozen
        hints: dict[str, ItemPose] | None = None,
    ) -> BoxTwin:
        """Locate the record's items in the cloud and build the world (the module docstring).

        ``hints``: where an earlier twin of this box located items (by instance): such an item is
        refined from there, without simulating its release again (the twin of the next step)."""
        hints = hints or {}
        t0 = time.perf_counter()
        scene = np.asarray(scene_xyz, np.float64)
        if scene.ndim != 2 or scene.shape[1] != 3 or len(scene) == 0:
            raise ValueError(f"the twin needs a scene cloud of shape (n, 3), got {scene.shape}")
        world = PackingWorld(library, box, visual=False)
        located: list[Located] = []
        unlocated: list[str] = []  # reset items no place in the cloud fits (hidden)
        placed_models: list[np.ndarray] = []
        free = np.ones(len(scene), bool)  # scene points no located item explains yet

        def add(name: str, instance: str, reg, how: str) -> None:
            pose = reg.pose
            world.add_item(name, (pose.x, pose.y, max(pose.z, 0.0) + 0.001), pose.yaw, instance)
            model = place(_model(library, name, config.model_points), pose)
            placed_models.append(model)
            free[explained(scene, [model], config.explained_distance)] = False
            located.append(Located(instance, name, pose, float(reg.fitness), how))

        # the reset's items first (they were there before any release)
        searched: list[tuple[str, str]] = []
        for k, name in enumerate(record.reset_items):
            instance, model = reset_instance(name, k), _model(library, name, config.model_points)
            reg = None
            if instance in hints:
                reg = register_item(model, scene, hints[instance], max_distance=config.register_distance)
            if reg is not None and reg.fitness >= config.min_fitness:
                add(name, instance, reg, "reset")
            else:
                searched.append((name, instance))
        # those not known yet, the best explanation first: each round searches every one left among
        # the points nothing explains and keeps the one whose fit explains the most of the cloud
        # (agreement times footprint: a small item also fits on a big one's top, not the reverse);
        # one that fits nowhere well (hidden under another item) is left out, and its points
        # become unknown geometry
        while searched:
            fits = [
                search_item(
                    _model(library, name, config.model_points),
                    scene,
                    region=free,
                    max_distance=config.register_distance,
                )
                for name, _ in searched
            ]
            scores = [
                agreement(f, _model(library, n, config.model_points), scene)
                for f, (n, _) in zip(fits, searched)
            ]
            eligible = [
                s * _footprint(library, n) if s >= config.min_search_fitness else 0.0
                for s, (n, _) in zip(scores, searched)
            ]
            best = int(np.argmax(eligible))
            if eligible[best] <= 0.0:
                unlocated.extend(instance for _, instance in searched)
                break
            name, instance = searched.pop(best)
            add(name, instance, fits[best], "reset")
        for k, release in enumerate(record.releases):
            instance, model = (
                release_instance(release.name, k),
                _model(library, release.name, config.model_points),
            )
            if instance in hints:
                initial, how = hints[instance], "known"
            else:  # where the twin itself lets it come to rest from its release
                rest = run_trial(world, release.name, *box.clip_xy(release.x, release.y), release.yaw)
                q = rest.final_quaternion_wxyz
                initial, how = ItemPose(*rest.final_position, wxyz_to_yaw(q)), "release"
            reg = register_item(model, scene, initial, max_distance=config.register_distance)
            agrees = agreement(reg, model, scene)
            if agrees < config.min_fitness:
                # it moved away only where the camera sees past it (rolled); one whose top the cloud
                # shows at or above where it was is there, hidden under an item released onto it
                # since: it stays (ICP has nothing of it to fit, and a search would put it on another
                # flat top, which a hidden box's outline fits as well)
                if seen_through(model, initial, scene) <= config.moved_seen_through:
                    reg, how = Registration(initial, reg.fitness, math.inf, 0), "covered"
                else:
                    found = search_item(model, scene, region=free, max_distance=config.register_distance)
                    if agreement(found, model, scene) > agrees:
                        reg, how = found, "search"
            add(release.name, instance, reg, how)
        world.settle(max_time=1.0)
        columns = _unknown_columns(scene[free], config)
        _add_columns(world, columns, config.unknown_cell)
        twin = cls(world, located, columns, config, 0.0, unlocated=unlocated)
        twin.scene_items = [SceneItem.from_state(s) for s in world.item_states()]
        twin.build_s = time.perf_counter() - t0
        return twin

    def check(self, item: str, x: float, y: float, yaw: float) -> TwinVerdict:
        """Drop ``item`` at (x, y, yaw) in the twin and judge where it comes to rest."""
        t0 = time.perf_counter()
        world, box = self.world, self.world.box
        x, y = box.clip_xy(x, y)
        outcome = run_trial(world, item, x, y, yaw)
        spec = world.library.spec(item)
        outside = outside_reason(box, outcome.final_position, spec.height, outcome.support)
        result = {**outcome.to_dict(), "outside": outside or ""}
        judgement = judge_placement(spec, (x, y), result, self.scene_items, box)
        stable = bool(outcome.stable) and not outside
        clause, reason = judgement.clause, judgement.reason
        if not stable and not outside:
            clause, reason = "unstable", "it did not come to rest stably in the twin"
        elif (why := self._unknown_problem(outcome, spec.size)) and stable:
            clause, reason = UNKNOWN, why
        accepted = stable and judgement.plausible and clause != UNKNOWN
        return TwinVerdict(
            float(x),
            float(y),
            float(yaw),
            accepted,
            stable,
            bool(judgement.plausible),
            clause,
            reason,
            tuple(float(v) for v in outcome.final_position),
            time.perf_counter() - t0,
        )

    def check_all(
        self, item: str, candidates: Sequence[tuple[float, float, float]], budget_s: float = math.inf
    ) -> list[TwinVerdict]:
        """Check candidates (x, y, yaw) best first until one is accepted or the budget is spent."""
        t0 = time.perf_counter()
        out: list[TwinVerdict] = []
        for x, y, yaw in candidates:
            if out and time.perf_counter() - t0 > budget_s:
                break
            verdict = self.check(item, x, y, yaw)
            out.append(verdict)
            if verdict.accepted:
                break
        return out

    def _unknown_problem(self, outcome: TrialOutcome, size: tuple[float, float, float]) -> str:
        """Why a rest touches or comes too near unknown geometry ("" if it does not)."""
        if UNKNOWN in outcome.contacts or UNKNOWN in outcome.supports or UNKNOWN in outcome.touching:
            return "it touches geometry the cell's record does not explain"
        if not len(self.unknown_columns):
            return ""
        corners = footprint_corners(outcome.final_position, size, wxyz_to_yaw(outcome.final_quaternion_wxyz))
        gap = _gap_to_points(corners, self.unknown_columns[:, :2]) - self.config.unknown_cell / 2
        if gap < self.config.clearance:
            return f"it rests {100 * max(gap, 0.0):.1f} cm from geometry the record does not explain"
        return ""


def reset_instance(name: str, k: int) -> str:
    """The twin's name for the k-th item of the record's reset. Not ``name#N``: the world names the
    item a check drops that way, and the acting item may be of a recorded item's family."""
    return f"{name}@reset{k}"


def release_instance(name: str, k: int) -> str:
    """The twin's name for the record's k-th release (see reset_instance)."""
    return f"{name}@{k}"


_MODELS: dict[tuple[str, int], np.ndarray] = {}


def _model(library: ItemLibrary, name: str, points: int) -> np.ndarray:
    """The item's complete cloud from the catalogue (its canonical rest, bottom centre at the
    origin), once per process."""
    key = (name, points)
    if key not in _MODELS:
        _MODELS[key] = np.asarray(item_cloud(name, min(points, ITEM_POINTS), 0, library).xyz, np.float64)
    return _MODELS[key]


def _footprint(library: ItemLibrary, name: str) -> float:
    size = library.spec(name).size
    return float(size[0] * size[1])


def _unknown_columns(points: np.ndarray, config: TwinConfig) -> np.ndarray:
    """Columns of the height field over the unexplained points above the floor: (x, y, top z)."""
    high = points[points[:, 2] > config.unknown_min_height]
    if not len(high):
        return np.empty((0, 3))
    cell = config.unknown_cell
    keys = np.floor(high[:, :2] / cell).astype(np.int64)
    uniq, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    tops = np.full(len(uniq), -np.inf)
    np.maximum.at(tops, inverse.reshape(-1), high[:, 2])
    keep = counts >= config.unknown_min_points
    centres = (uniq[keep] + 0.5) * cell
    return np.column_stack([centres, tops[keep]])


def _add_columns(world: PackingWorld, columns: np.ndarray, cell: float) -> None:
    """Static boxes from the floor up to each column's top, named ``unknown`` in contacts."""
    if not len(columns):
        return
    builder = world.scene.create_actor_builder()
    material = world.material(world.physics.box_friction)
    for x, y, top in columns:
        half = (cell / 2, cell / 2, max(top, 0.002) / 2)
        builder.add_box_collision(sapien.Pose([x, y, half[2]]), half_size=half, material=material)
    entity = builder.build_static(name=UNKNOWN)
    world.static_names[entity.per_scene_id] = UNKNOWN


def _gap_to_points(corners: np.ndarray, points: np.ndarray) -> float:
    """The smallest distance (m, xy) from a footprint rectangle to any of the points (0 inside)."""
    origin = corners[0]
    u, v = corners[1] - origin, corners[3] - origin
    lu, lv = np.linalg.norm(u), np.linalg.norm(v)
    u, v = u / lu, v / lv
    rel = points - origin
    a, b = rel @ u, rel @ v
    du = np.maximum(np.maximum(-a, a - lu), 0.0)
    dv = np.maximum(np.maximum(-b, b - lv), 0.0)
    return float(np.min(np.hypot(du, dv)))
