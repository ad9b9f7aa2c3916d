"""The SAPIEN packing world: an open carton box on the ground and the items inside it.

Box frame = world frame: origin at the inner floor centre, z up, x/y along the walls. An item
actor's pose is the pose of its bottom centre (the meshes are built that way), so positions read off
the world are directly the placement positions the model predicts.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import sapien

from pack_msgs_py.box import DEFAULT_BOX, BoxSpec
from pack_msgs_py.poses import xyzw_to_wxyz, yaw_to_quaternion
from pack_sim.assets.catalogue import ItemSpec
from pack_sim.assets.item_library import ItemLibrary

_DOWN = np.array([0, 0, -1], np.float32)

REST_SAMPLE_STEPS = 4
"""settle() reads the watched poses every this many steps (1/60 s at the default timestep): a
trial then stops within a few steps of coming to rest, and reading poses stays cheap next to the
physics steps in between."""


@dataclass(frozen=True)
class PhysicsConfig:
    """Simulation settings; friction is per item (catalogue), restitution near zero like cardboard."""

    timestep: float = 1 / 240
    position_iterations: int = 12
    velocity_iterations: int = 2
    box_friction: float = 0.6
    restitution: float = 0.0


@dataclass
class PlacedItem:
    """An item instance in the world: its catalogue entry and its SAPIEN entity."""

    instance: str
    spec: ItemSpec
    entity: sapien.Entity
    body: sapien.physx.PhysxRigidDynamicComponent | None = field(repr=False)  # None: visual-only mirror

    @property
    def pose(self) -> sapien.Pose:
        return self.entity.pose

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.entity.pose.p, dtype=float)

    @property
    def quaternion_wxyz(self) -> np.ndarray:
        return np.asarray(self.entity.pose.q, dtype=float)


class PackingWorld:
    """A SAPIEN scene with the carton box; add, remove, settle items; save and restore exact state."""

    def __init__(
        self,
        library: ItemLibrary | None = None,
        box: BoxSpec = DEFAULT_BOX,
        physics: PhysicsConfig | None = None,
        visual: bool = True,
    ) -> None:
        """``visual=False``: a physics-only world (no render system, no visual meshes), for a world
        that is never rendered itself, such as PackingSim's, whose camera looks at a mirror."""
        self.library = library or ItemLibrary()
        self.box = box
        self.physics = physics or PhysicsConfig()
        self.visual = visual
        scene_config = sapien.physx.PhysxSceneConfig()
        scene_config.enable_enhanced_determinism = True
        sapien.physx.set_scene_config(scene_config)
        body_config = sapien.physx.PhysxBodyConfig()
        body_config.solver_position_iterations = self.physics.position_iterations
        body_config.solver_velocity_iterations = self.physics.velocity_iterations
        sapien.physx.set_body_config(body_config)
        self.scene = sapien.Scene() if visual else sapien.Scene([sapien.physx.PhysxCpuSystem()])
        self.scene.set_timestep(self.physics.timestep)
        if visual:
            self.scene.set_ambient_light([0.45, 0.45, 0.45])
            self.scene.add_directional_light([0.2, 0.3, -1.0], [0.75, 0.75, 0.72])
        self.items: dict[str, PlacedItem] = {}
        self._counter = itertools.count()
        self._materials: dict[float, sapien.physx.PhysxMaterial] = {}
        self.static_names: dict[int, str] = {}
        self._build_box()

    # --- construction -------------------------------------------------------------------------
    def material(self, friction: float) -> sapien.physx.PhysxMaterial:
        if friction not in self._materials:
            self._materials[friction] = self.scene.create_physical_material(
                friction, friction, self.physics.restitution
            )
        return self._materials[friction]

    def _build_box(self) -> None:
        """Floor and four walls as separate static bodies, so contacts say which one was touched."""
        b = self.box
        mat = self.material(self.physics.box_friction)
        color = sapien.render.RenderMaterial(base_color=[*b.color, 1.0], roughness=0.9)
        wall_h = (b.inner_z + b.floor) / 2
        wall_zc = b.inner_z / 2 - b.floor / 2
        pieces = {
            "floor": ((0, 0, -b.floor / 2), (b.half_x + b.wall, b.half_y + b.wall, b.floor / 2)),
            "wall_+x": ((b.half_x + b.wall / 2, 0, wall_zc), (b.wall / 2, b.half_y + b.wall, wall_h)),
            "wall_-x": ((-b.half_x - b.wall / 2, 0, wall_zc), (b.wall / 2, b.half_y + b.wall, wall_h)),
            "wall_+y": ((0, b.half_y + b.wall / 2, wall_zc), (b.half_x, b.wall / 2, wall_h)),
            "wall_-y": ((0, -b.half_y - b.wall / 2, wall_zc), (b.half_x, b.wall / 2, wall_h)),
        }
        for name, (center, half) in pieces.items():
            builder = self.scene.create_actor_builder()
            builder.add_box_collision(half_size=half, material=mat)
            if self.visual:
                builder.add_box_visual(half_size=half, material=color)
            entity = builder.build_static(name=f"box_{name}")
            entity.set_pose(sapien.Pose(center))
            self.static_names[entity.per_scene_id] = "floor" if name == "floor" else "wall"
        ground = self.scene.add_ground(
            altitude=-b.floor,
            render=self.visual,
            render_half_size=[2, 2],
            render_material=sapien.render.RenderMaterial(base_color=[0.35, 0.35, 0.38, 1]),
        )
        self.static_names[ground.per_scene_id] = "ground"

    def add_item(
        self,
        name: str,
        position: tuple[float, float, float] | np.ndarray,
        yaw: float = 0.0,
        instance: str | None = None,
    ) -> PlacedItem:
        """Spawn a dynamic item with its bottom centre at `position` (box frame) and the given yaw."""
        spec = self.library.spec(name)
        asset = self.library.asset(name)
        instance = instance or f"{name}#{next(self._counter)}"
        if instance in self.items:
            raise ValueError(f"item instance {instance!r} already exists")
        density = spec.mass / asset.collision_volume
        builder = self.scene.create_actor_builder()
        mat = self.material(spec.friction)
        for path in asset.collision_paths:
            builder.add_convex_collision_from_file(str(path), material=mat, density=density)
        if self.visual:
            builder.add_visual_from_file(str(asset.visual_path))
        entity = builder.build(name=instance)
        entity.set_pose(sapien.Pose(np.asarray(position, dtype=float), xyzw_to_wxyz(yaw_to_quaternion(yaw))))
        body = entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        placed = PlacedItem(instance, spec, entity, body)
        self.items[instance] = placed
        return placed

    def add_visual_item(self, name: str, pose: sapien.Pose, instance: str) -> PlacedItem:
        """A visual-only (kinematic, collision-free) copy of an item, for a rendering mirror."""
        if not self.visual:
            raise ValueError("a physics-only world (visual=False) holds no visual items")
        spec = self.library.spec(name)
        builder = self.scene.create_actor_builder()
        builder.add_visual_from_file(str(self.library.asset(name).visual_path))
        entity = builder.build_kinematic(name=instance)
        entity.set_pose(pose)
        placed = PlacedItem(instance, spec, entity, None)
        self.items[instance] = placed
        return placed

    def mirror(self, source: PackingWorld) -> None:
        """Make this world's items visual copies of `source`'s, at their current poses."""
        for instance in list(self.items):
            if (
                instance not in source.items
                or source.items[instance].spec.name != self.items[instance].spec.name
            ):
                self.remove_item(instance)
        for instance, placed in source.items.items():
            if instance in self.items:
                self.items[instance].entity.set_pose(placed.pose)
            else:
                self.add_visual_item(placed.spec.name, placed.pose, instance)

    def remove_item(self, instance: str) -> None:
        placed = self.items.pop(instance)
        self.scene.remove_entity(placed.entity)

    def clear_items(self) -> None:
        """Remove every item; instance numbering restarts so a scene's names depend only on its seed."""
        for instance in list(self.items):
            self.remove_item(instance)
        self._counter = itertools.count()

    # --- simulation ---------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.scene.step()

    def settle(
        self,
        max_time: float = 3.0,
        hold_time: float = 0.15,
        pos_tol: float = 0.001,
        rot_tol_deg: float = 0.5,
        items: list[PlacedItem] | None = None,
    ) -> tuple[bool, float]:
        """Step until no item's pose differs by more than pos_tol / rot_tol_deg from its pose
        hold_time earlier.

        Rest is judged on pose change over a window rather than on instantaneous velocity, because
        PhysX contacts on flat convex bases can buzz at a few cm/s while the item stays put. The
        window slides: the test (pose now against pose hold_time ago) is made every
        REST_SAMPLE_STEPS steps rather than once per window laid end to end from the drop, so a
        trial stops within a few steps of the first moment it holds, not up to a window later;
        whatever rested under windows end to end rests here too, at the same test.
        Returns (at rest, simulated time).
        """
        dt = self.physics.timestep
        every = REST_SAMPLE_STEPS
        span = max(1, math.ceil(max(1, round(hold_time / dt)) / every))  # readings back = hold_time
        entities = [p.entity for p in (items if items is not None else self.items.values())]
        tol2 = pos_tol * pos_tol
        cos_half = math.cos(math.radians(rot_tol_deg) / 2)
        history: deque[list[tuple[list[float], list[float]]]] = deque(maxlen=span + 1)
        history.append(_poses(entities))
        steps = int(round(max_time / dt))
        step = self.scene.step
        for k in range(1, steps + 1):
            step()
            if k % every:
                continue
            now = _poses(entities)
            history.append(now)
            if len(history) > span and _still(history[0], now, tol2, cos_half):
                return True, k * dt
        return False, steps * dt

    def save_state(self) -> bytes:
        """Exact physics state (poses and velocities of every body) for cheap restores between trials."""
        return self.scene.physx_system.pack()

    def restore_state(self, state: bytes) -> None:
        self.scene.physx_system.unpack(state)

    # --- queries ------------------------------------------------------------------------------
    def item_states(self) -> list[dict]:
        """Items with their labels and bottom-centre poses, as plain dicts (JSON-ready)."""
        return [
            {
                "name": p.spec.name,
                "instance": p.instance,
                "hard": p.spec.hard,
                "stackable": p.spec.stackable,
                "position": [round(float(v), 5) for v in p.position],
                "quaternion_wxyz": [round(float(v), 5) for v in p.quaternion_wxyz],
                "size": list(p.spec.size),
            }
            for p in self.items.values()
        ]

    def body_name(self, entity: sapien.Entity) -> str:
        """'floor', 'wall', 'ground' or an item instance name."""
        return self.static_names.get(entity.per_scene_id, entity.name)

    def surface_height(self, x: float, y: float, top: float = 2.0) -> tuple[float, str]:
        """Height of the highest surface under (x, y) and the name of what it belongs to."""
        hit = self._ray_down(x, y, top)
        if hit is None:
            return -self.box.floor, "none"
        return float(hit.position[2]), self.body_name(hit.component.entity)

    def _ray_down(self, x: float, y: float, top: float = 2.0) -> sapien.physx.PhysxRayHit | None:
        """The first hit of a ray straight down from (x, y, top), or None."""
        return self.scene.physx_system.raycast(np.array([x, y, top], np.float32), _DOWN, top + 1.0)

    def footprint_height(
        self, spec_size: tuple[float, float, float], x: float, y: float, yaw: float, spacing: float = 0.01
    ) -> tuple[float, str]:
        """Highest surface under an item's (yawed) rectangular footprint centred at (x, y).

        Raycasts a grid no coarser than `spacing` (so a small item under a big one is not missed)
        and treats a footprint that reaches past the inner walls as resting on the rim: the walls
        are thinner than any grid would reliably hit. The same rays as surface_height, cast in
        one loop that names only the highest hit (a trial casts about 75).
        """
        hx, hy = spec_size[0] / 2, spec_size[1] / 2
        nu = max(3, int(np.ceil(2 * hx / spacing)) + 1)
        nv = max(3, int(np.ceil(2 * hy / spacing)) + 1)
        u, v = np.meshgrid(np.linspace(-hx, hx, nu), np.linspace(-hy, hy, nv))
        c, s = np.cos(yaw), np.sin(yaw)
        px, py = x + c * u - s * v, y + s * u + c * v
        if np.abs(px).max() > self.box.half_x or np.abs(py).max() > self.box.half_y:
            return self.box.inner_z, "wall"
        best_z, best_hit, missed = -np.inf, None, False
        for qx, qy in zip(px.ravel().tolist(), py.ravel().tolist()):
            hit = self._ray_down(qx, qy)
            if hit is None:
                missed = True
                continue
            z = float(hit.position[2])
            if z > best_z:
                best_z, best_hit = z, hit
        if best_hit is None or (missed and -self.box.floor > best_z):
            return -self.box.floor, "none"
        return best_z, self.body_name(best_hit.component.entity)

    def min_separation(self, placed: PlacedItem) -> float:
        """The smallest separation of any contact point of the item (negative: penetration; inf:
        no contact), what contacts_with reports per partner, without the impulse sums."""
        best = np.inf
        for contact in self.scene.get_contacts():
            if placed.entity in [b.entity for b in contact.bodies]:
                for point in contact.points:
                    best = min(best, float(point.separation))
        return best

    def contacts_with(self, placed: PlacedItem) -> dict[str, dict[str, float]]:
        """Per contact partner: total impulse, its vertical part (``lift``: how much of the item's
        weight the partner carries), the impulse-weighted mean contact height and the smallest
        separation."""
        out: dict[str, dict[str, float]] = {}
        for contact in self.scene.get_contacts():
            entities = [b.entity for b in contact.bodies]
            if placed.entity not in entities:
                continue
            other = entities[1] if entities[0] is placed.entity else entities[0]
            name = self.body_name(other)
            rec = out.setdefault(
                name, {"impulse": 0.0, "lift": 0.0, "z_weighted": 0.0, "min_separation": np.inf}
            )
            for point in contact.points:
                imp = float(np.linalg.norm(point.impulse))
                rec["impulse"] += imp
                rec["lift"] += abs(float(point.impulse[2]))
                rec["z_weighted"] += imp * float(point.position[2])
                rec["min_separation"] = min(rec["min_separation"], float(point.separation))
        for rec in out.values():
            rec["mean_z"] = rec["z_weighted"] / rec["impulse"] if rec["impulse"] > 0 else np.nan
        return out


def _poses(entities: list[sapien.Entity]) -> list[tuple[list[float], list[float]]]:
    """(position, quaternion) of each entity as plain floats: cheap to read every few steps."""
    out = []
    for entity in entities:
        pose = entity.pose
        out.append((pose.p.tolist(), pose.q.tolist()))
    return out


def _still(
    then: list[tuple[list[float], list[float]]],
    now: list[tuple[list[float], list[float]]],
    tol2: float,
    cos_half: float,
) -> bool:
    """Every entity moved less than sqrt(tol2) and turned less than 2 acos(cos_half) between two readings."""
    for (p0, q0), (p1, q1) in zip(then, now):
        if (p1[0] - p0[0]) ** 2 + (p1[1] - p0[1]) ** 2 + (p1[2] - p0[2]) ** 2 >= tol2:
            return False
        dot = abs(q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3])
        norms = math.sqrt(
            (q0[0] ** 2 + q0[1] ** 2 + q0[2] ** 2 + q0[3] ** 2)
            * (q1[0] ** 2 + q1[1] ** 2 + q1[2] ** 2 + q1[3] ** 2)
        )
        if dot <= cos_half * norms:
            return False
    return True
