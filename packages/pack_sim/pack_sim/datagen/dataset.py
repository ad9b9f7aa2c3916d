"""The interaction dataset on disk: shards of scenes with K placement trials each, plus a manifest.

    <dataset>/manifest.json          config, seed, code version, per-shard counts, sha256, positive rates
    <dataset>/shard_00000.npz ...    one independent unit of work each (its scenes, item clouds, trials)

A shard holds S scenes (partial scene cloud, per-point instance, scene items as JSON, acting item),
the complete clouds of the acting items it uses, and T trials (query point, yaw, raw physical
outcome, plausibility verdict, label). Raw outcomes are kept so labels can be recomputed when the
rule changes, without re-simulating. Every file is written atomically; readers validate the
manifest, the shard's header, its checksum and every array's shape and dtype, and reject anything
that does not match with a DatasetError naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from pack_msgs_py.cloud_files import atomic_write
from pack_sim.assets.catalogue import TRAINING_ITEMS

FORMAT_VERSION = 1
Labels = Literal["semantic", "stability"]
MANIFEST = "manifest.json"


class DatasetError(ValueError):
    """A dataset folder, manifest or shard that is missing, corrupt or does not match."""


@dataclass(frozen=True)
class DatasetConfig:
    """Everything that determines the dataset's content (with the code version)."""

    labels: Labels = "semantic"
    scenes: int = 500
    trials_per_scene: int = 16
    shard_size: int = 16  # scenes per shard
    n_points: int = 10000  # scene cloud
    m_points: int = 10000  # item cloud
    seed: int = 0
    empty_fraction: float = 0.1  # share of empty-box scenes (the first item of an order)
    min_items: int = 1
    max_items: int = 5
    pool: tuple[str, ...] = TRAINING_ITEMS  # scene and acting items
    catalogue: str = ""  # a catalogue file of your own items (pack_sim.assets.mesh_items); "" = built-in
    variety: bool = False  # every item a variant of its pool family (pack_sim.assets.variants)
    order_fraction: float = 0.0  # share of scenes that are the first 1-9 items of an order
    proposal_fraction: float = 0.0  # share of trials aimed at places the rule can accept
    ycb_root: str = ""  # real YCB models (and a catalogue's YCB-folder items); "" = generated meshes
    order_packer: str = ""  # "path#sha": this checkpoint packs a share of the order prefixes
    order_model_share: float = 0.5  # with order_packer: the share of order scenes the model packs

    def __post_init__(self) -> None:
        if self.labels not in ("semantic", "stability"):
            raise ValueError(f"labels must be 'semantic' or 'stability', got {self.labels!r}")
        for name in ("scenes", "trials_per_scene", "shard_size", "n_points", "m_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not 0 <= self.empty_fraction < 1:
            raise ValueError(f"empty_fraction must be in [0, 1), got {self.empty_fraction}")
        for name in ("order_fraction", "proposal_fraction", "order_model_share"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.empty_fraction + self.order_fraction > 1:
            raise ValueError("empty_fraction + order_fraction must be at most 1")
        if not 0 <= self.min_items <= self.max_items:
            raise ValueError("need 0 <= min_items <= max_items")
        object.__setattr__(self, "pool", tuple(self.pool))

    @property
    def scene_mode(self) -> str:
        """Semantic labels come with rule-built scenes; stability labels with random ones (the baseline)."""
        return "semantic" if self.labels == "semantic" else "random"

    @property
    def num_shards(self) -> int:
        return -(-self.scenes // self.shard_size)

    def shard_scenes(self, shard: int) -> range:
        return range(shard * self.shard_size, min((shard + 1) * self.shard_size, self.scenes))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pool"] = list(self.pool)
        for name, off in (
            ("catalogue", ""),
            ("ycb_root", ""),
            ("variety", False),
            ("order_fraction", 0.0),
            ("proposal_fraction", 0.0),
            ("order_packer", ""),
            ("order_model_share", 0.5),
        ):
            if d[name] == off:  # datasets made before these options keep their digest
                del d[name]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DatasetConfig:
        try:
            return cls(**{**d, "pool": tuple(d["pool"])})
        except (TypeError, KeyError) as exc:
            raise DatasetError(f"dataset config is malformed: {exc}") from exc

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


def shard_name(index: int) -> str:
    return f"shard_{index:05d}.npz"


# Array name -> (dtype kind check, shape template). S scenes, N points, I items, M item points, T trials.
SHARD_ARRAYS: dict[str, tuple[str, tuple]] = {
    "scene_index": ("i", ("S",)),
    "scene_seed": ("i", ("S",)),
    "scene_xyz": ("f4", ("S", "N", 3)),
    "scene_rgb": ("u1", ("S", "N", 3)),
    "scene_instance": ("i", ("S", "N")),  # index into the scene's item list; -1 floor, -2 other
    "scene_items": ("U", ("S",)),  # JSON list of item states per scene
    "acting": ("U", ("S",)),
    "acting_hard": ("b", ("S",)),  # the acting item's labels and size when the data was made
    "acting_stackable": ("b", ("S",)),
    "acting_size": ("f4", ("S", 3)),
    "acting_item_index": ("i", ("S",)),  # into item_names
    "item_names": ("U", ("I",)),
    "item_xyz": ("f4", ("I", "M", 3)),
    "item_rgb": ("u1", ("I", "M", 3)),
    "trial_scene": ("i", ("T",)),
    "trial_point": ("i", ("T",)),
    "trial_xyz": ("f4", ("T", 3)),
    "trial_yaw": ("f4", ("T",)),
    "stable": ("b", ("T",)),
    "at_rest": ("b", ("T",)),
    "inside_box": ("b", ("T",)),
    "start_penetration": ("b", ("T",)),
    "final_position": ("f4", ("T", 3)),
    "final_quaternion_wxyz": ("f4", ("T", 4)),
    "drift_xy": ("f4", ("T",)),
    "rotation_change_deg": ("f4", ("T",)),
    "support": ("U", ("T",)),
    "plausible": ("b", ("T",)),
    "clause": ("U", ("T",)),
    "ms": ("f4", ("T",)),
    "md": ("f4", ("T",)),
    "label": ("b", ("T",)),
}

OPTIONAL_ARRAYS: dict[str, tuple[str, tuple]] = {
    "supports": ("U", ("T",)),  # every partner carrying the item, '|'-joined (absent: just support)
    "touching": ("U", ("T",)),  # every partner it touches, '|'-joined
    "proposal": ("U", ("T",)),  # where the drop was aimed: pack_sim.datagen.proposals.PROPOSAL_KINDS
    "scene_kind": ("U", ("S",)),  # empty | rule | order | order_model | random
}
"""Arrays newer shards carry; older shards without them stay readable."""


def _check_dtype(name: str, arr: np.ndarray, kind: str, where: str) -> None:
    ok = {
        "i": np.issubdtype(arr.dtype, np.integer),
        "b": arr.dtype == np.bool_,
        "U": arr.dtype.kind == "U",
    }.get(kind, arr.dtype == np.dtype(kind))
    if not ok:
        raise DatasetError(f"{where}: array {name!r} has dtype {arr.dtype}, expected {kind}")


def validate_shard_arrays(
    arrays: dict[str, np.ndarray], where: str, n_points: int | None = None, m_points: int | None = None
) -> dict[str, int]:
    """Check every array's presence, dtype and shape, and index ranges; returns the dimensions."""
    dims: dict[str, int] = {}
    if n_points is not None:
        dims["N"] = n_points
    if m_points is not None:
        dims["M"] = m_points
    wanted = {**SHARD_ARRAYS, **{k: v for k, v in OPTIONAL_ARRAYS.items() if k in arrays}}
    for name, (kind, shape) in wanted.items():
        if name not in arrays:
            raise DatasetError(f"{where}: missing array {name!r}")
        arr = arrays[name]
        _check_dtype(name, arr, kind, where)
        if arr.ndim != len(shape):
            raise DatasetError(f"{where}: array {name!r} has {arr.ndim} dimensions, expected {len(shape)}")
        for axis, want in enumerate(shape):
            have = arr.shape[axis]
            if isinstance(want, int):
                ok = have == want
            else:
                ok = dims.setdefault(want, have) == have
            if not ok:
                raise DatasetError(
                    f"{where}: array {name!r} has shape {arr.shape}, expected {shape} with {dims}"
                )
    if dims["T"] and (arrays["trial_scene"].min() < 0 or arrays["trial_scene"].max() >= dims["S"]):
        raise DatasetError(f"{where}: trial_scene indexes outside the shard's {dims['S']} scenes")
    if dims["T"] and (arrays["trial_point"].min() < 0 or arrays["trial_point"].max() >= dims["N"]):
        raise DatasetError(f"{where}: trial_point indexes outside the scene cloud")
    if dims["S"] and (
        arrays["acting_item_index"].min() < 0 or arrays["acting_item_index"].max() >= dims["I"]
    ):
        raise DatasetError(f"{where}: acting_item_index outside item_names")
    if not np.isfinite(arrays["scene_xyz"]).all() or not np.isfinite(arrays["item_xyz"]).all():
        raise DatasetError(f"{where}: non-finite points in the clouds")
    return dims


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_shard(path: Path, arrays: dict[str, np.ndarray], header: dict) -> str:
    """Validate, then write the shard atomically; returns its sha256."""
    validate_shard_arrays(arrays, str(path))

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez(fh, header=np.array(json.dumps(header)), **arrays)

    atomic_write(path, write)
    return file_sha256(path)


def read_shard_file(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a shard's header and arrays, with errors that name the file (no validation against a manifest)."""
    if not path.is_file():
        raise DatasetError(f"shard {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise DatasetError(f"shard {path} is corrupt or not a shard: {exc}") from exc
    if "header" not in arrays:
        raise DatasetError(f"shard {path} has no header")
    try:
        header = json.loads(str(arrays.pop("header")))
    except json.JSONDecodeError as exc:
        raise DatasetError(f"shard {path}: header is not JSON: {exc}") from exc
    if not isinstance(header, dict) or header.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"shard {path}: unsupported format (expected format_version {FORMAT_VERSION})")
    return header, arrays


@dataclass
class ShardRecord:
    index: int
    file: str
    scenes: int
    trials: int
    positives: int
    stable: int
    plausible: int
    sha256: str

    @property
    def positive_rate(self) -> float:
        return self.positives / self.trials if self.trials else 0.0


@dataclass
class Manifest:
    config: DatasetConfig
    code_version: str
    shards: dict[int, ShardRecord] = field(default_factory=dict)

    def to_dict(self) -> dict:
        shards = [
            asdict(self.shards[k]) | {"positive_rate": round(self.shards[k].positive_rate, 4)}
            for k in sorted(self.shards)
        ]
        trials = sum(s.trials for s in self.shards.values())
        positives = sum(s.positives for s in self.shards.values())
        return {
            "format_version": FORMAT_VERSION,
            "config": self.config.to_dict(),
            "config_digest": self.config.digest(),
            "code_version": self.code_version,
            "complete": len(self.shards) == self.config.num_shards,
            "totals": {
                "shards": len(self.shards),
                "scenes": sum(s.scenes for s in self.shards.values()),
                "trials": trials,
                "positives": positives,
                "positive_rate": round(positives / trials, 4) if trials else 0.0,
            },
            "shards": shards,
        }

    def save(self, folder: Path) -> None:
        text = json.dumps(self.to_dict(), indent=1)
        atomic_write(folder / MANIFEST, lambda tmp: tmp.write_text(text))

    @classmethod
    def load(cls, folder: Path) -> Manifest:
        path = folder / MANIFEST
        if not path.is_file():
            raise DatasetError(f"{folder} is not a dataset: no {MANIFEST}")
        try:
            d = json.loads(path.read_text())
            if d.get("format_version") != FORMAT_VERSION:
                raise DatasetError(f"{path}: unsupported format_version {d.get('format_version')!r}")
            config = DatasetConfig.from_dict(d["config"])
            shards = {
                int(s["index"]): ShardRecord(**{k: s[k] for k in ShardRecord.__dataclass_fields__})
                for s in d["shards"]
            }
            return cls(config, str(d["code_version"]), shards)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, DatasetError):
                raise
            raise DatasetError(f"{path} is malformed: {exc}") from exc


class DatasetReader:
    """Validated access to a generated dataset's shards."""

    def __init__(self, folder: str | Path, require_complete: bool = True) -> None:
        self.folder = Path(folder)
        self.manifest = Manifest.load(self.folder)
        self.config = self.manifest.config
        if require_complete and len(self.manifest.shards) != self.config.num_shards:
            raise DatasetError(
                f"{self.folder}: incomplete dataset ({len(self.manifest.shards)} of "
                f"{self.config.num_shards} shards); rerun the generator to finish it"
            )

    @property
    def shard_indices(self) -> list[int]:
        return sorted(self.manifest.shards)

    def load_shard(self, index: int, verify_checksum: bool = True) -> dict[str, np.ndarray]:
        record = self.manifest.shards.get(index)
        if record is None:
            raise DatasetError(f"{self.folder}: shard {index} is not in the manifest")
        path = self.folder / record.file
        if verify_checksum and path.is_file() and file_sha256(path) != record.sha256:
            raise DatasetError(f"shard {path} does not match the manifest's checksum (corrupt or replaced)")
        header, arrays = read_shard_file(path)
        if header.get("config_digest") != self.config.digest() or header.get("shard") != index:
            raise DatasetError(
                f"shard {path} belongs to another dataset or shard "
                f"(config {header.get('config_digest')}, shard {header.get('shard')})"
            )
        dims = validate_shard_arrays(arrays, str(path), self.config.n_points, self.config.m_points)
        if dims["S"] != record.scenes or dims["T"] != record.trials:
            raise DatasetError(
                f"shard {path}: {dims['S']} scenes / {dims['T']} trials, manifest says "
                f"{record.scenes} / {record.trials}"
            )
        return arrays

    def __iter__(self):
        for index in self.shard_indices:
            yield self.load_shard(index)
