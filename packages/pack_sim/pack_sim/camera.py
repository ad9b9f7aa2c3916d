"""A RealSense-like pinhole camera above the box, and the partial 6D scene cloud it sees.

SAPIEN's Position picture is in the OpenGL camera frame (x right, y up, z backward); ROS's optical
frame is x right, y down, z forward. The cloud is returned in the box frame (what the model uses)
and in the camera optical frame, with the transform between them, so a node can publish either.

Rendering on the CPU (lavapipe) costs about 0.2 us a pixel, and only the pixels that see the inside
of the box become the cloud. A capture can therefore be limited to the window of the image that
can see the box's inside (``box_window``): a smaller camera with the same intrinsics, its principal
point shifted, renders exactly those pixels of the full image, so the cloud is the full frame's.
The cameras render with SAPIEN's default shader less the pictures nobody reads (``camera_shader``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien
from scipy.spatial.transform import Rotation

from pack_msgs_py.sensing import CAMERA_HEIGHT, SCENE_POINTS
from pack_sim.camera_shader import add_camera
from pack_sim.world import PackingWorld

# OpenGL camera axes -> ROS optical axes (flip y and z).
GL_TO_OPTICAL = np.diag([1.0, -1.0, -1.0, 1.0])

WINDOW_SIDES = (336, 384, 432, 480)
"""Square window cameras, made on first use (an empty box needs 336 px at the default mount, a full
one up to the image's height); a window wider than the largest renders the full image."""
WINDOW_MARGIN_PX = 2


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole intrinsics (RealSense D435-like colour stream at 640 x 480) and the mount above the box."""

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float | None = None  # defaults to the image centre
    cy: float | None = None
    height_above_floor: float = CAMERA_HEIGHT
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
    """One capture: colour image, per-pixel box-frame positions, validity mask and instance ids.

    A windowed capture holds the window's pixels only; ``origin`` is its top-left pixel (column,
    row) in the full image."""

    color: np.ndarray  # (H, W, 3) uint8
    xyz_box: np.ndarray  # (H, W, 3) float32, box frame
    valid: np.ndarray  # (H, W) bool: a surface was hit within the far plane
    entity_ids: np.ndarray | None  # (H, W) int32: SAPIEN per-scene entity id (0 = none); None: not taken
    box_from_optical: np.ndarray  # (4, 4) transform of the optical frame in the box frame
    origin: tuple[int, int] = (0, 0)


@dataclass
class SceneCloud:
    """The partial 6D scene cloud: box-frame xyz, rgb, and the item instance each point belongs to."""

    xyz: np.ndarray  # (n, 3) float32, box frame
    rgb: np.ndarray  # (n, 3) uint8
    instance: np.ndarray | None  # (n,) str: item instance name, 'floor', 'wall'; None: not asked for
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
        self.camera = add_camera(world.scene, "top_camera", c.width, c.height, c.near, c.far)
        cx, cy = c.principal_point
        self.camera.set_perspective_parameters(c.near, c.far, c.fx, c.fy, cx, cy, 0.0)
        self.camera.set_entity_pose(look_down_pose(c.x, c.y, c.height_above_floor))
        self._windows: dict[tuple[int, int], sapien.render.RenderCameraComponent] = {}

    def capture(
        self, segmentation: bool = True, window: tuple[int, int, int, int] | None = None
    ) -> CameraFrame:
        """Render the scene once. ``segmentation=False`` skips the instance-id picture (a cloud of
        xyz and rgb does not need it); ``window`` (u0, v0, u1, v1) renders only those pixels of the
        full image (see ``box_window``), through the smallest window camera that holds them."""
        camera, origin = self._camera_for(window)
        self.world.scene.update_render()
        camera.take_picture()
        position = camera.get_picture("Position")  # (H, W, 4) float32, OpenGL camera frame
        color = camera.get_picture("Color")  # (H, W, 4) float32 in [0, 1]
        seg = camera.get_picture("Segmentation") if segmentation else None  # [..., 1] = entity id
        model = np.asarray(camera.get_model_matrix(), dtype=np.float64)  # OpenGL camera -> world
        rotation, translation = model[:3, :3].T.astype(np.float32), model[:3, 3].astype(np.float32)
        xyz = position[..., :3] @ rotation  # float32 throughout: the picture's own precision
        xyz += translation
        rgb = color[..., :3] * np.float32(255)
        np.round(rgb, out=rgb)
        np.clip(rgb, 0, 255, out=rgb)
        return CameraFrame(
            color=rgb.astype(np.uint8),
            xyz_box=xyz,
            valid=position[..., 3] < 1.0,
            entity_ids=seg[..., 1].astype(np.int32) if seg is not None else None,
            box_from_optical=model @ GL_TO_OPTICAL,
            origin=origin,
        )

    def _camera_for(
        self, window: tuple[int, int, int, int] | None
    ) -> tuple[sapien.render.RenderCameraComponent, tuple[int, int]]:
        """The camera that renders `window` (made once per size and re-aimed), and its origin."""
        c = self.config
        if window is None:
            return self.camera, (0, 0)
        u0, v0, u1, v1 = window
        side = next((s for s in WINDOW_SIDES if s >= max(u1 - u0, v1 - v0)), None)
        if side is None or side >= max(c.width, c.height):
            return self.camera, (0, 0)
        w, h = min(side, c.width), min(side, c.height)  # smaller than the image: side < its longer edge
        ou = min(max(0, (u0 + u1 - w) // 2), c.width - w)
        ov = min(max(0, (v0 + v1 - h) // 2), c.height - h)
        camera = self._windows.get((w, h))
        if camera is None:
            camera = add_camera(self.world.scene, f"top_camera_{w}x{h}", w, h, c.near, c.far)
            camera.set_entity_pose(look_down_pose(c.x, c.y, c.height_above_floor))
            self._windows[(w, h)] = camera
        cx, cy = c.principal_point
        camera.set_perspective_parameters(c.near, c.far, c.fx, c.fy, cx - ou, cy - ov, 0.0)
        return camera, (ou, ov)


def box_window(config: CameraConfig, world: PackingWorld) -> tuple[int, int, int, int] | None:
    """Pixel window (u0, v0, u1, v1) of the full image holding every pixel that can see the box's
    inside: the inner floor, and each item's visual bounding box clipped to the inner walls (a
    cloud point is on one or the other). None when the whole image is needed.

    A straight-down pinhole maps box point (x, y, z) to u = cx + fx (x - x_cam) / (h - z),
    v = cy - fy (y - y_cam) / (h - z); a box's image lies within the bounds of its corners' images.
    """
    b = world.box
    hx, hy = b.half_x, b.half_y
    boxes = [(-hx, -hy, -0.01, hx, hy, 0.0)]
    for placed in world.items.values():
        lo, hi = world.library.visual_bounds(placed.spec.name)
        local = np.array([(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        pose = placed.pose.to_transformation_matrix()
        pts = local @ pose[:3, :3].T + pose[:3, 3]  # the mesh lies within these corners' bounds
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        x0, y0, x1, y1 = max(lo[0], -hx), max(lo[1], -hy), min(hi[0], hx), min(hi[1], hy)
        if x0 <= x1 and y0 <= y1 and hi[2] > -0.01:
            boxes.append((x0, y0, max(lo[2], -0.01), x1, y1, hi[2]))
    corners = np.array(
        [(x, y, z) for x0, y0, z0, x1, y1, z1 in boxes for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    )
    depth = config.height_above_floor - corners[:, 2]
    if depth.min() <= config.near:
        return None
    cx, cy = config.principal_point
    u = cx + config.fx * (corners[:, 0] - config.x) / depth
    v = cy - config.fy * (corners[:, 1] - config.y) / depth
    m = WINDOW_MARGIN_PX
    u0, v0 = max(0, int(np.floor(u.min())) - m), max(0, int(np.floor(v.min())) - m)
    u1, v1 = min(config.width, int(np.ceil(u.max())) + m), min(config.height, int(np.ceil(v.max())) + m)
    return u0, v0, u1, v1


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


def scene_cloud(
    frame: CameraFrame, world: PackingWorld, n_points: int = SCENE_POINTS, seed: int = 0
) -> SceneCloud:
    """Crop a capture to the box and downsample it to exactly n_points (seeded, uniform over pixels)."""
    if n_points <= 0:
        raise ValueError(f"n_points must be positive, got {n_points}")
    pixels = np.flatnonzero(crop_to_box(frame, world))  # row-major: a window keeps the full order
    if len(pixels) == 0:
        raise RuntimeError("the camera sees no point inside the box: check the camera pose")
    rng = np.random.default_rng(seed)
    chosen = pixels[rng.choice(len(pixels), n_points, replace=len(pixels) < n_points)]
    instance = None
    if frame.entity_ids is not None:
        names = entity_names(world)
        ids, where = np.unique(frame.entity_ids.reshape(-1)[chosen], return_inverse=True)
        instance = np.array([names.get(int(i), "none") for i in ids], dtype=object)[where]
    xyz, rgb = frame.xyz_box.reshape(-1, 3)[chosen], frame.color.reshape(-1, 3)[chosen]
    return SceneCloud(xyz, rgb, instance, frame.box_from_optical)


def entity_names(world: PackingWorld) -> dict[int, str]:
    """SAPIEN per-scene entity id -> 'floor' / 'wall' / item instance name."""
    names = {eid: name for eid, name in world.static_names.items()}
    for placed in world.items.values():
        names[placed.entity.per_scene_id] = placed.instance
    return names
