"""The simulated packing cell in one object: world, camera, scene generation, observation, placement.

This is the ROS-free core that the CLIs, the data generator and the sim node all drive.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pack_msgs_py.box import DEFAULT_BOX, BoxSpec
from pack_msgs_py.payloads import PlacementResult, SceneItemState, SceneState
from pack_msgs_py.sensing import SCENE_POINTS
from pack_sim.assets.catalogue import TRAINING_ITEMS
from pack_sim.assets.item_cloud import ItemCloud, item_cloud
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.camera import (
    CameraConfig,
    CameraFrame,
    SceneCloud,
    TopDownCamera,
    box_window,
    scene_cloud,
)
from pack_sim.geometry import outside_reason
from pack_sim.scene_generation import GeneratedScene, SceneMode, generate_scene
from pack_sim.trial import TrialConfig, TrialOutcome, run_trial
from pack_sim.world import PackingWorld


@dataclass
class Observation:
    frame: CameraFrame
    cloud: SceneCloud


class PackingSim:
    """A packing world with its top-down camera.

    Physics and rendering live in two SAPIEN scenes. Every reset builds a fresh physics world, so
    a scene's simulation depends on its seed alone, never on what this process simulated before
    (PhysX results drift in the last bits with an actor's history); it is physics-only, as it is
    never rendered. The camera stays in a long-lived view world that mirrors the physics world's
    items before each render, because a new camera costs seconds of renderer warm-up.
    """

    def __init__(
        self,
        camera: CameraConfig | None = None,
        n_points: int = SCENE_POINTS,
        ycb_root: str | Path | None = None,
        trial: TrialConfig | None = None,
        library: ItemLibrary | None = None,
        box: BoxSpec = DEFAULT_BOX,
        catalogue: str | Path | None = None,
    ) -> None:
        """``catalogue``: a YAML file of your own items (pack_sim.assets.mesh_items)."""
        self.library = library or ItemLibrary.from_files(catalogue, ycb_root)
        self.world = PackingWorld(self.library, box, visual=False)
        self.view = PackingWorld(self.library, box)
        self.camera = TopDownCamera(self.view, camera)
        self.n_points = n_points
        self.trial_config = trial or TrialConfig()
        self.scene: GeneratedScene | None = None

    def reset(
        self,
        seed: int = 0,
        items: list[str] | None = None,
        mode: SceneMode = "semantic",
        pool: tuple[str, ...] = TRAINING_ITEMS,
        require_fit: bool = False,
    ) -> GeneratedScene:
        """Empty the box and build a scene from a seed (items sampled from `pool` unless given).

        ``require_fit``: a scene with an item that does not end up in the box (see
        ``pack_sim.geometry.outside_reason``) raises SceneDoesNotFitError and the previous scene
        stays, as a cell must refuse to start from a box it cannot hold. A scene that cannot be built
        (an unknown item) leaves the previous one too."""
        previous = self.world, self.scene
        self.world = PackingWorld(self.library, self.world.box, self.world.physics, visual=False)
        try:
            self.scene = generate_scene(self.world, seed, mode, pool, items)
        except Exception:  # an unknown item, a bad mode: the box stays as it was
            self.world, self.scene = previous
            raise
        if require_fit:
            outside = [
                f"{s['instance']} {reason}"
                for s in self.item_states()
                if (reason := outside_reason(self.world.box, s["position"], s["size"][2]))
            ]
            if outside:
                self.world, self.scene = previous
                raise SceneDoesNotFitError(
                    f"{len(outside)} of the {len(items or [])} item(s) do not fit in the box: "
                    + "; ".join(outside[:5])
                    + ("; ..." if len(outside) > 5 else "")
                )
        return self.scene

    def observe(self, seed: int = 0, instances: bool = True, full_frame: bool = True) -> Observation:
        """Render the camera and return the frame and the downsampled scene cloud in the box frame.

        ``instances=False``: no segmentation picture, ``cloud.instance`` is None (a cloud of xyz
        and rgb, as the cell publishes, does not need it). ``full_frame=False``: only the window of
        the image that can see the box's inside is rendered (``camera.box_window``); the cloud is
        the full frame's (the same pixels, rendered to within float rounding), the frame is the
        window (its ``origin`` says where), and the render costs about half."""
        self.view.mirror(self.world)
        window = None if full_frame else box_window(self.camera.config, self.view)
        frame = self.camera.capture(segmentation=instances, window=window)
        return Observation(frame, scene_cloud(frame, self.view, self.n_points, seed))

    def item_cloud(self, name: str, m: int | None = None, seed: int = 0) -> ItemCloud:
        """The item's complete cloud of ``m`` points (None: the scene cloud's count)."""
        m = self.n_points if m is None else m
        if m < 1:
            raise ValueError(f"an item cloud needs at least 1 point, got {m}")
        return item_cloud(name, m, seed, self.library)

    def trial(self, item: str, x: float, y: float, yaw: float = 0.0) -> TrialOutcome:
        """A placement trial that leaves the world as it was."""
        return run_trial(self.world, item, x, y, yaw, self.trial_config)

    def place(
        self, item: str, x: float, y: float, yaw: float = 0.0, keep_if_unstable: bool = True
    ) -> TrialOutcome:
        """Drop the item and keep it where it comes to rest (packing one item of an order).

        A drop that is not kept is undone exactly (the item taken out, every other body back where
        it was), as a robot would pick a toppled item up again: see ``keeps``.
        """
        state, before = self.world.save_state(), set(self.world.items)
        outcome = run_trial(self.world, item, x, y, yaw, self.trial_config, keep=True)
        if not self.keeps(outcome, keep_if_unstable):
            for instance in set(self.world.items) - before:
                self.world.remove_item(instance)
            self.world.restore_state(state)
        return outcome

    def outside_reason(self, outcome: TrialOutcome) -> str | None:
        """Why the drop did not come to rest in the box, or None (the box is a hard limit)."""
        spec = self.library.spec(outcome.item)
        return outside_reason(self.world.box, outcome.final_position, spec.height, outcome.support)

    def keeps(self, outcome: TrialOutcome, keep_if_unstable: bool) -> bool:
        """Whether a drop stays: in the box, and stable unless ``keep_if_unstable``."""
        return self.outside_reason(outcome) is None and (outcome.stable or keep_if_unstable)

    def item_states(self) -> list[dict]:
        return self.world.item_states()

    def scene_state(self, stamp: float = 0.0) -> SceneState:
        """The box contents as the suite's SceneState payload (what the sim node publishes)."""
        seed = self.scene.seed if self.scene is not None else None
        return SceneState(
            items=tuple(SceneItemState(**s) for s in self.item_states()), seed=seed, stamp=stamp
        )


class SceneDoesNotFitError(ValueError):
    """A requested scene whose items do not all end up in the box; the message names them."""


def placement_result(
    outcome: TrialOutcome, request_id: str = "", error: str = "", outside: str | None = None
) -> PlacementResult:
    """A trial outcome as the suite's PlacementResult payload."""
    fields = {f: getattr(outcome, f) for f in PlacementResult.__dataclass_fields__ if hasattr(outcome, f)}
    return PlacementResult(request_id=request_id, error=error, outside=outside or "", **fields)
