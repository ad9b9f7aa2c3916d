"""Point clouds on disk: the suite's .npz cloud file and binary PLY export, written atomically.

A cloud file is what one tool hands the next (a scene from the simulator to the predictor, a
recording's conditioned cloud to an evaluation): xyz (N, 3) float32 and rgb (N, 3) uint8 in the
frame named by `frame_id`, plus optional per-point arrays (e.g. 'instance', 'affordance') and a
JSON metadata string. Loading validates everything and names what is wrong.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .names import BOX_FRAME

CLOUD_FILE_VERSION = 1


class CloudFileError(ValueError):
    """A cloud file that is missing, corrupt, or whose arrays have the wrong shape or type."""


@dataclass
class CloudFile:
    xyz: np.ndarray  # (N, 3) float32
    rgb: np.ndarray  # (N, 3) uint8
    frame_id: str = BOX_FRAME
    point_fields: dict[str, np.ndarray] = field(default_factory=dict)  # per-point arrays, length N
    arrays: dict[str, np.ndarray] = field(default_factory=dict)  # other arrays (e.g. a 4x4 transform)
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.xyz)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write) -> Path:
    """Call write(tmp_path) then rename onto path, so readers never see a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes files private; give them the usual mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def validate_cloud(xyz: np.ndarray, rgb: np.ndarray, what: str = "cloud") -> tuple[np.ndarray, np.ndarray]:
    """Shapes (N, 3), finite xyz, rgb as uint8; raises CloudFileError naming the problem."""
    xyz = np.asarray(xyz)
    rgb = np.asarray(rgb)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise CloudFileError(f"{what}: xyz must have shape (N, 3), got {xyz.shape}")
    if len(xyz) == 0:
        raise CloudFileError(f"{what}: the cloud is empty")
    if rgb.shape != xyz.shape:
        raise CloudFileError(f"{what}: rgb shape {rgb.shape} does not match xyz shape {xyz.shape}")
    if not np.issubdtype(xyz.dtype, np.floating):
        raise CloudFileError(f"{what}: xyz must be floating point, got {xyz.dtype}")
    if not np.isfinite(xyz).all():
        raise CloudFileError(f"{what}: xyz holds {int((~np.isfinite(xyz)).any(1).sum())} non-finite points")
    if np.issubdtype(rgb.dtype, np.floating):
        if not np.isfinite(rgb).all() or rgb.min() < 0 or rgb.max() > 1:
            raise CloudFileError(f"{what}: float rgb must be finite and in [0, 1]")
        rgb = np.round(rgb * 255)
    elif rgb.dtype != np.uint8 and (rgb.min() < 0 or rgb.max() > 255):
        raise CloudFileError(f"{what}: integer rgb must be in 0..255")
    return xyz.astype(np.float32), rgb.astype(np.uint8)


def save_cloud(path: str | Path, cloud: CloudFile) -> Path:
    """Write a cloud file (.npz) atomically."""
    xyz, rgb = validate_cloud(cloud.xyz, cloud.rgb, str(path))
    payload: dict[str, np.ndarray] = {"xyz": xyz, "rgb": rgb}
    for name, values in cloud.point_fields.items():
        values = np.asarray(values)
        if len(values) != len(xyz):
            raise CloudFileError(
                f"{path}: point field {name!r} has {len(values)} values for {len(xyz)} points"
            )
        payload[f"field_{name}"] = values.astype(str) if values.dtype == object else values
    for name, values in cloud.arrays.items():
        payload[f"array_{name}"] = np.asarray(values)
    header = {"version": CLOUD_FILE_VERSION, "frame_id": cloud.frame_id, "meta": cloud.meta}
    payload["header"] = np.array(json.dumps(header))

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **payload)

    return atomic_write(path, write)


def load_cloud(path: str | Path) -> CloudFile:
    """Read and validate a cloud file; every failure is a CloudFileError that names the file."""
    path = Path(path)
    if not path.is_file():
        raise CloudFileError(f"cloud file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            contents = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise CloudFileError(f"cloud file {path} is not a readable .npz: {exc}") from exc
    for key in ("xyz", "rgb", "header"):
        if key not in contents:
            raise CloudFileError(f"cloud file {path} has no {key!r} array")
    try:
        header = json.loads(str(contents["header"]))
    except json.JSONDecodeError as exc:
        raise CloudFileError(f"cloud file {path}: header is not JSON: {exc}") from exc
    if not isinstance(header, dict) or header.get("version") != CLOUD_FILE_VERSION:
        raise CloudFileError(
            f"cloud file {path}: unsupported header {header!r} (expected version {CLOUD_FILE_VERSION})"
        )
    xyz, rgb = validate_cloud(contents["xyz"], contents["rgb"], str(path))
    fields = {k[len("field_") :]: v for k, v in contents.items() if k.startswith("field_")}
    for name, values in fields.items():
        if len(values) != len(xyz):
            raise CloudFileError(
                f"cloud file {path}: point field {name!r} has {len(values)} values for {len(xyz)} points"
            )
    arrays = {k[len("array_") :]: v for k, v in contents.items() if k.startswith("array_")}
    return CloudFile(xyz, rgb, str(header.get("frame_id", BOX_FRAME)), fields, arrays, header.get("meta", {}))


def save_ply(path: str | Path, xyz: np.ndarray, rgb: np.ndarray) -> Path:
    """Binary little-endian PLY: x, y, z float and red, green, blue uchar (CloudCompare, Open3D read it)."""
    xyz, rgb = validate_cloud(xyz, rgb, str(path))
    vertex = np.empty(
        len(xyz),
        dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")],
    )
    vertex["x"], vertex["y"], vertex["z"] = xyz.T
    vertex["red"], vertex["green"], vertex["blue"] = rgb.T
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(xyz)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    ).encode()

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(vertex.tobytes())

    return atomic_write(path, write)
