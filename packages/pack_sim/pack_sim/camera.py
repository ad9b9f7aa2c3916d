"""A RealSense-like pinhole camera above the box, and the partial 6D scene cloud it sees.

SAPIEN's Position picture is in the OpenGL camera frame (x right, y up, z backward); ROS's optical
frame is x right, y down, z forward. The cloud is returned in the box frame (what the model uses)
and in the camera optical frame, with the transform between them, so a node can publish either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien
from scipy.spatial.transform import Rotation

from pack_sim.world import PackingWorld

# OpenGL camera axes -> ROS optical axes (flip y and z).
GL_TO_OPTICAL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole intrinsics (RealSense D435-like colour stream at 640 x 480) and the mount above the box."""

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float | None = None  # defaults to the image centre
    cy: float | None = None
    height_above_floor: float = 0.75
    x: float = 0.0
    y: float = 0.0
    near: float = 0.05
    far: float = 3.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"camera size and focal lengths must be positive, got {self}")
        if self.height_above_floor <= 0.3:
            raise ValueError("camera must be above the box rim (height_above_floor > 0.3 m)")

    @property
    def principal_point(self) -> tuple[float, float]:
        return (
            self.width / 2 if self.cx is None else self.cx,
            self.height / 2 if self.cy is None else self.cy,
        )

    def intrinsic_matrix(self) -> np.ndarray:
        cx, cy = self.principal_point
        return np.array([[self.fx, 0, cx], [0, self.fy, cy], [0, 0, 1.0]])


@dataclass
class CameraFrame:
    """One capture: colour image, per-pixel box-frame positions, validity mask and instance ids."""

    color: np.ndarray  # (H, W, 3) uint8
    xyz_box: np.ndarray  # (H, W, 3) float32, box frame
    valid: np.ndarray  # (H, W) bool: a surface was hit within the far plane
    entity_ids: np.ndarray  # (H, W) int32: SAPIEN per-scene entity id of the surface (0 = none)
    box_from_optical: np.ndarray  # (4, 4) transform of the optical frame in the box frame


@dataclass
class SceneCloud:
    """The partial 6D scene cloud: box-frame xyz, rgb, and the item instance each point belongs to."""

    xyz: np.ndarray  # (n, 3) float32, box frame
    rgb: np.ndarray  # (n, 3) uint8
    instance: np.ndarray  # (n,) str: item instance name, 'floor', 'wall'
    box_from_optical: np.ndarray  # (4, 4)

    @property
    def xyz_optical(self) -> np.ndarray:
        """The same points in the camera optical frame (x right, y down, z forward)."""
        inv = np.linalg.inv(self.box_from_optical)
        return (self.xyz @ inv[:3, :3].T + inv[:3, 3]).astype(np.float32)

    def __len__(self) -> int:
        return len(self.xyz)


def look_down_pose(x: float, y: float, z: float) -> sapien.Pose:
    """SAPIEN camera entity pose looking straight down, image right = box +x, image up = box +y.

    The entity frame is x forward, y left, z up; its axes map to box -z, -x and +y.
    """
    entity_axes_in_box = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
    qx, qy, qz, qw = Rotation.from_matrix(entity_axes_in_box).as_quat()
    return sapien.Pose([x, y, z], [qw, qx, qy, qz])


class TopDownCamera:
    """The pinhole camera mounted above the box centre, looking down."""

    def __init__(self, world: PackingWorld, config: CameraConfig | None = None) -> None:
        self.world = world
        self.config = config or CameraConfig()
        c = self.config
        self.camera = world.scene.add_camera("top_camera", c.width, c.height, 1.0, c.near, c.far)
        cx, cy = c.principal_point
        self.camera.set_perspective_parameters(c.near, c.far, c.fx, c.fy, cx, cy, 0.0)
        self.camera.set_entity_pose(look_down_pose(c.x, c.y, c.height_above_floor))

    def capture(self) -> CameraFrame:
        self.world.scene.update_render()
        self.camera.take_picture()
        position = self.camera.get_picture("Position")  # (H, W, 4) float32, OpenGL camera frame
        color = self.camera.get_picture("Color")  # (H, W, 4) float32 in [0, 1]
        seg = self.camera.get_picture("Segmentation")  # (H, W, 4) uint32: [..., 1] = entity id
        model = np.asarray(self.camera.get_model_matrix(), dtype=np.float64)  # OpenGL camera -> world
        valid = position[..., 3] < 1.0
        pts = position[..., :3].reshape(-1, 3).astype(np.float64)
        xyz = (pts @ model[:3, :3].T + model[:3, 3]).reshape(position.shape[:2] + (3,))
        return CameraFrame(
            color=np.clip(np.round(color[..., :3] * 255), 0, 255).astype(np.uint8),
            xyz_box=xyz.astype(np.float32),
            valid=valid,
            entity_ids=seg[..., 1].astype(np.int32),
            box_from_optical=model @ GL_TO_OPTICAL,
        )


def crop_to_box(
    frame: CameraFrame, world: PackingWorld, wall_margin: float = 0.003, max_above_rim: float = 0.3
) -> np.ndarray:
    """Mask of pixels inside the box's inner walls (walls themselves excluded), floor up to above the rim."""
    b = world.box
    x, y, z = frame.xyz_box[..., 0], frame.xyz_box[..., 1], frame.xyz_box[..., 2]
    return (
        frame.valid
        & (np.abs(x) < b.half_x - wall_margin)
        & (np.abs(y) < b.half_y - wall_margin)
        & (z > -0.01)
        & (z < b.inner_z + max_above_rim)
    )


def scene_cloud(frame: CameraFrame, world: PackingWorld, n_points: int = 10000, seed: int = 0) -> SceneCloud:
    """Crop a capture to the box and downsample it to exactly n_points (seeded, uniform over pixels)."""
    if n_points <= 0:
        raise ValueError(f"n_points must be positive, got {n_points}")
    mask = crop_to_box(frame, world)
    xyz = frame.xyz_box[mask]
    if len(xyz) == 0:
        raise RuntimeError("the camera sees no point inside the box: check the camera pose")
    rgb = frame.color[mask]
    ids = frame.entity_ids[mask]
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(xyz), n_points, replace=len(xyz) < n_points)
    names = entity_names(world)
    instance = np.array([names.get(int(i), "none") for i in ids[idx]], dtype=object)
    return SceneCloud(xyz[idx], rgb[idx], instance, frame.box_from_optical)


def entity_names(world: PackingWorld) -> dict[int, str]:
    """SAPIEN per-scene entity id -> 'floor' / 'wall' / item instance name."""
    names = {eid: name for eid, name in world.static_names.items()}
    for placed in world.items.values():
        names[placed.entity.per_scene_id] = placed.instance
    return names
