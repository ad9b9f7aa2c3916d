"""Interaction data generation: scenes, K placement trials per scene, labels, shards, resume, workers.

Scene i of a dataset is fully determined by (config.seed, i): its items, its acting item (the
training items taken in a seeded shuffled round-robin, so every item acts equally often), the cloud
downsampling and the trial positions. A shard is a range of scene indices, so shards are independent
tasks: any number of local workers, or a cluster running one shard per job, produce the same files.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing as mp
import os
import queue
import signal
import subprocess
import threading
import time
import warnings
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing.managers import SyncManager
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pack_sim.assets.catalogue import CATALOGUE, ItemSpec
from pack_sim.assets.variants import TRAINING_VARIANTS, variant_name
from pack_sim.datagen.dataset import (
    FORMAT_VERSION,
    DatasetConfig,
    DatasetError,
    Manifest,
    ShardRecord,
    file_sha256,
    read_shard_file,
    shard_name,
    validate_shard_arrays,
    write_shard,
)
from pack_sim.datagen.order_packers import OrderPacker, order_packer_class
from pack_sim.datagen.proposals import applicable_kinds, nearest_point, propose
from pack_sim.geometry import footprint_half_extents
from pack_sim.labels import judge_trial, label_of
from pack_sim.packing_sim import PackingSim
from pack_sim.plausibility import ActingItem, SceneItem
from pack_sim.scene_generation import ROUND_SHAPES, ScenePlanner, sample_scene_items

ITEM_CLOUD_SEED = 0


def code_version() -> str:
    """Hash of the pack_sim sources (plus the git commit when available): what made the data."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        h.update(path.read_bytes())
    version = h.hexdigest()[:12]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{version}+git.{commit}" if commit else version


def scene_rng(config: DatasetConfig, scene_index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([config.seed, 1, scene_index]))


def acting_item_for(config: DatasetConfig, scene_index: int) -> str:
    """Round-robin over the pool in a seeded order per block: every item acts equally often."""
    block, offset = divmod(scene_index, len(config.pool))
    order = np.random.default_rng(np.random.SeedSequence([config.seed, 2, block])).permutation(
        len(config.pool)
    )
    return config.pool[int(order[offset])]


def trial_yaw(rng: np.random.Generator, shape: str) -> float:
    """Boxes, cans and bottles go down aligned with the walls; round fruit at any yaw."""
    if shape in ROUND_SHAPES:
        return float(rng.uniform(0, 2 * np.pi))
    return float(rng.choice([0.0, np.pi / 2]))


@dataclass
class SceneSample:
    scene_index: int
    scene_seed: int
    xyz: np.ndarray
    rgb: np.ndarray
    instance: np.ndarray  # int16 index into items; -1 floor, -2 anything else
    items: list[dict]
    acting: ActingItem
    trials: list[dict]
    kind: str = "rule"  # empty | rule | order | order_model | random


ORDER_LENGTH = 10
"""Order scenes are the first 1..ORDER_LENGTH-1 items of an order of this length."""


def scene_items_for(config: DatasetConfig, rng: np.random.Generator) -> tuple[str, list[str]]:
    """(scene kind, items): an empty box, a rule scene of min..max items, or an order's first items."""
    u = rng.random()
    if u < config.empty_fraction:
        return "empty", []
    if u < config.empty_fraction + config.order_fraction:
        n = int(rng.integers(1, ORDER_LENGTH))
        return "order", [str(config.pool[i]) for i in rng.integers(0, len(config.pool), n)]
    kind = "rule" if config.scene_mode == "semantic" else "random"
    return kind, sample_scene_items(rng, config.pool, max(1, config.min_items), config.max_items)


def with_variants(
    config: DatasetConfig,
    names: list[str],
    rng: np.random.Generator,
    variants: tuple[int, ...] = TRAINING_VARIANTS,
) -> list[str]:
    """Each family name as one of ``variants`` (variety data), else unchanged."""
    if not config.variety:
        return names
    # Your own catalogue items (meshes) keep their one look; every built-in family is generated.
    return [variant_name(n, int(rng.choice(variants))) if n in CATALOGUE else n for n in names]


_ORDER_PACKER: tuple[str, OrderPacker] | None = None  # per worker process: (tag, packer)


def order_packer(tag: str) -> OrderPacker:
    """The checkpoint that packs model order prefixes, loaded once per process (the ``model``
    entry point of ``pack_sim.order_packers``: it packs through the cell's placement loop)."""
    global _ORDER_PACKER
    if _ORDER_PACKER is None or _ORDER_PACKER[0] != tag:
        _ORDER_PACKER = (tag, order_packer_class()(tag))
    return _ORDER_PACKER[1]


def trial_drop(
    planner: ScenePlanner, spec: ItemSpec, xyz: np.ndarray, rng: np.random.Generator, fraction: float
) -> tuple[str, int, float]:
    """(proposal kind, scene point, yaw) of one trial: a uniform point, or with probability
    ``fraction`` a proposal of a kind the box offers, snapped to the cloud."""
    if fraction > 0 and rng.random() < fraction:
        kinds = applicable_kinds(planner, spec)
        kind = kinds[int(rng.integers(len(kinds)))]
        aim = propose(kind, planner, spec, rng)
        if aim is not None:
            hx, hy = footprint_half_extents(spec.size, aim[2])
            return kind, nearest_point(xyz, aim[0], aim[1], (hx, hy, planner.world.box)), aim[2]
    return "uniform", int(rng.integers(len(xyz))), trial_yaw(rng, spec.shape)


@dataclass
class BuiltScene:
    """Scene i built in the sim's fresh physics world: its seed, kind, and the random streams that
    its trials go on drawing from."""

    scene_seed: int
    kind: str
    rng: np.random.Generator
    looks: np.random.Generator


def build_scene_for(sim: PackingSim, config: DatasetConfig, scene_index: int) -> BuiltScene:
    """Build scene i in a fresh physics world: the state every one of its trials starts from."""
    rng = scene_rng(config, scene_index)
    looks = np.random.default_rng(np.random.SeedSequence([config.seed, 3, scene_index]))  # variants
    scene_seed = int(rng.integers(2**31))
    kind, items = scene_items_for(config, rng)
    items = with_variants(config, items, looks)
    if kind == "order" and config.order_packer and looks.random() < config.order_model_share:
        kind = "order_model"  # the model packs this prefix: its own mistakes are in the box
        sim.reset(scene_seed, [], config.scene_mode)
        order_packer(config.order_packer).pack(sim, items, scene_seed)
    else:
        sim.reset(scene_seed, items, "order" if kind == "order" else config.scene_mode)
    return BuiltScene(scene_seed, kind, rng, looks)


def generate_scene_sample(sim: PackingSim, config: DatasetConfig, scene_index: int) -> SceneSample:
    """Build scene i, observe it, and run its K trials from the restored scene state.

    One render per scene, of only the pixels that can see the box's inside (the cloud is the full
    frame's; ``PackingSim.observe``)."""
    built = build_scene_for(sim, config, scene_index)
    scene_seed, kind, rng, looks = built.scene_seed, built.kind, built.rng, built.looks
    obs = sim.observe(seed=scene_seed, full_frame=False)
    states = sim.item_states()
    index_of = {s["instance"]: k for k, s in enumerate(states)}
    code = {name: index_of.get(name, -1 if name == "floor" else -2) for name in set(obs.cloud.instance)}
    instance = np.fromiter(map(code.__getitem__, obs.cloud.instance), np.int16, len(obs.cloud))
    acting = with_variants(config, [acting_item_for(config, scene_index)], looks)[0]
    spec = sim.library.spec(acting)
    acting_item = ActingItem(spec.name, spec.hard, spec.stackable, spec.size)
    scene_items = [SceneItem.from_state(s) for s in states]
    box = sim.world.box
    trials = []
    if config.proposal_fraction > 0:
        planner = ScenePlanner(sim.world, looks)
        drops = [
            trial_drop(planner, spec, obs.cloud.xyz, looks, config.proposal_fraction)
            for _ in range(config.trials_per_scene)
        ]
    else:  # the original draw, so datasets made before proposals come out the same
        points = rng.choice(
            len(obs.cloud), size=config.trials_per_scene, replace=config.trials_per_scene > len(obs.cloud)
        )
        drops = [("uniform", int(p), None) for p in points]
    for proposal, point, aimed_yaw in drops:
        x, y, z = (float(v) for v in obs.cloud.xyz[point])
        x = float(np.clip(x, -box.half_x, box.half_x))
        y = float(np.clip(y, -box.half_y, box.half_y))
        yaw = trial_yaw(rng, spec.shape) if aimed_yaw is None else aimed_yaw
        outcome = sim.trial(acting, x, y, yaw)
        verdict = judge_trial(
            acting_item,
            outcome.final_position,
            outcome.final_quaternion_wxyz,
            outcome.support,
            scene_items,
            box,
            stable=outcome.stable,
            supports=outcome.supports,
            touching=outcome.touching,
        )
        trials.append(
            {
                "point": int(point),
                "xyz": (x, y, z),
                "yaw": yaw,
                "outcome": outcome,
                "plausible": verdict.plausible,
                "clause": verdict.clause,
                "ms": verdict.ms,
                "md": verdict.md,
                "label": label_of(config.labels, outcome.stable, verdict.plausible),
                "proposal": proposal,
            }
        )
    return SceneSample(
        scene_index, scene_seed, obs.cloud.xyz, obs.cloud.rgb, instance, states, acting_item, trials, kind
    )


def shard_arrays(
    samples: list[SceneSample], item_clouds: dict[str, tuple[np.ndarray, np.ndarray]]
) -> dict[str, np.ndarray]:
    """Stack scene samples into the shard's arrays (see pack_sim.datagen.dataset.SHARD_ARRAYS)."""
    names = sorted({s.acting.name for s in samples})
    trials = [(k, t) for k, s in enumerate(samples) for t in s.trials]
    outs = [t["outcome"] for _k, t in trials]

    def col(fn, dtype, shape=()):
        return np.array([fn(k, t, o) for (k, t), o in zip(trials, outs)], dtype=dtype).reshape(
            (len(trials), *shape)
        )

    m = next(iter(item_clouds.values()))[0].shape[0] if item_clouds else 0
    return {
        "scene_index": np.array([s.scene_index for s in samples], np.int64),
        "scene_seed": np.array([s.scene_seed for s in samples], np.int64),
        "scene_xyz": np.stack([s.xyz for s in samples]).astype(np.float32),
        "scene_rgb": np.stack([s.rgb for s in samples]).astype(np.uint8),
        "scene_instance": np.stack([s.instance for s in samples]).astype(np.int16),
        "scene_items": np.array([json.dumps(s.items) for s in samples], dtype=str),
        "acting": np.array([s.acting.name for s in samples], dtype=str),
        "acting_hard": np.array([s.acting.hard for s in samples], dtype=bool),
        "acting_stackable": np.array([s.acting.stackable for s in samples], dtype=bool),
        "acting_size": np.array([s.acting.size for s in samples], np.float32).reshape(len(samples), 3),
        "acting_item_index": np.array([names.index(s.acting.name) for s in samples], np.int32),
        "item_names": np.array(names, dtype=str),
        "item_xyz": np.stack([item_clouds[n][0] for n in names]).astype(np.float32).reshape(len(names), m, 3),
        "item_rgb": np.stack([item_clouds[n][1] for n in names]).astype(np.uint8).reshape(len(names), m, 3),
        "trial_scene": col(lambda k, t, o: k, np.int32),
        "trial_point": col(lambda k, t, o: t["point"], np.int32),
        "trial_xyz": col(lambda k, t, o: t["xyz"], np.float32, (3,)),
        "trial_yaw": col(lambda k, t, o: t["yaw"], np.float32),
        "stable": col(lambda k, t, o: o.stable, bool),
        "at_rest": col(lambda k, t, o: o.at_rest, bool),
        "inside_box": col(lambda k, t, o: o.inside_box, bool),
        "start_penetration": col(lambda k, t, o: o.start_penetration, bool),
        "final_position": col(lambda k, t, o: o.final_position, np.float32, (3,)),
        "final_quaternion_wxyz": col(lambda k, t, o: o.final_quaternion_wxyz, np.float32, (4,)),
        "drift_xy": col(lambda k, t, o: o.drift_xy, np.float32),
        "rotation_change_deg": col(lambda k, t, o: o.rotation_change_deg, np.float32),
        "support": np.array([o.support for o in outs] or [""], dtype=str)[: len(outs)],
        "supports": np.array(["|".join(o.supports) for o in outs] or [""], dtype=str)[: len(outs)],
        "touching": np.array(["|".join(o.touching) for o in outs] or [""], dtype=str)[: len(outs)],
        "proposal": np.array([t["proposal"] for _k, t in trials] or [""], dtype=str)[: len(trials)],
        "scene_kind": np.array([s.kind for s in samples], dtype=str),
        "plausible": col(lambda k, t, o: t["plausible"], bool),
        "clause": np.array([t["clause"] for _k, t in trials] or [""], dtype=str)[: len(trials)],
        "ms": col(lambda k, t, o: t["ms"], np.float32),
        "md": col(lambda k, t, o: t["md"], np.float32),
        "label": col(lambda k, t, o: t["label"], bool),
    }


class ShardGenerator:
    """Owns one PackingSim (one SAPIEN scene) and generates whole shards with it."""

    def __init__(self, config: DatasetConfig) -> None:
        self.config = config
        self.sim = PackingSim(
            n_points=config.n_points, catalogue=config.catalogue or None, ycb_root=config.ycb_root or None
        )
        self._item_clouds: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def item_cloud(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        if name not in self._item_clouds:
            cloud = self.sim.item_cloud(name, self.config.m_points, seed=ITEM_CLOUD_SEED)
            self._item_clouds[name] = (cloud.xyz, cloud.rgb)
        return self._item_clouds[name]

    def generate(self, shard: int, on_scene=None, on_sample=None) -> tuple[dict[str, np.ndarray], dict]:
        """The shard's arrays and header; ``on_scene(trials, positives)`` after each scene (progress),
        ``on_sample(SceneSample)`` too (the raw outcomes, e.g. for a benchmark)."""
        samples = []
        for i in self.config.shard_scenes(shard):
            sample = generate_scene_sample(self.sim, self.config, i)
            samples.append(sample)
            if on_scene is not None:
                on_scene(len(sample.trials), sum(t["label"] for t in sample.trials))
            if on_sample is not None:
                on_sample(sample)
        clouds = {s.acting.name: self.item_cloud(s.acting.name) for s in samples}
        arrays = shard_arrays(samples, clouds)
        header = {
            "format_version": FORMAT_VERSION,
            "config_digest": self.config.digest(),
            "shard": shard,
            "scene_range": [self.config.shard_scenes(shard).start, self.config.shard_scenes(shard).stop],
        }
        return arrays, header


def shard_record(index: int, arrays: dict[str, np.ndarray], sha: str) -> ShardRecord:
    return ShardRecord(
        index=index,
        file=shard_name(index),
        scenes=int(len(arrays["scene_index"])),
        trials=int(len(arrays["label"])),
        positives=int(arrays["label"].sum()),
        stable=int(arrays["stable"].sum()),
        plausible=int(arrays["plausible"].sum()),
        sha256=sha,
    )


def write_generated_shard(out: Path, generator: ShardGenerator, shard: int, on_scene=None) -> ShardRecord:
    arrays, header = generator.generate(shard, on_scene)
    sha = write_shard(out / shard_name(shard), arrays, header)
    return shard_record(shard, arrays, sha)


# --- worker processes -------------------------------------------------------------------------
_WORKER: ShardGenerator | None = None
_PROGRESS = None


def die_with_parent(parent: int) -> None:
    """Make this worker process end when the process that started it (pid ``parent``) ends,
    however it ends (a SIGKILLed generate_data must not leave workers writing shards and holding
    memory).

    Linux's parent-death signal covers the usual case; a watchdog thread that sees the parent pid
    change covers the rest (the signal fires when the parent's spawning thread ends, and it does
    not exist elsewhere). The parent's pid is passed in: a spawned worker runs this only after
    importing torch and SAPIEN, seconds after it started, and a parent killed meanwhile has already
    been replaced by init as ``os.getppid()``: those workers once stayed behind for good."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent already ended before the signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="parent_watchdog", daemon=True).start()


@contextlib.contextmanager
def _started_manager(ctx):
    """A multiprocessing manager (for the progress queue) whose server dies with this process too."""
    manager = SyncManager(ctx=ctx)
    manager.start(die_with_parent, (os.getpid(),))
    try:
        yield manager
    finally:
        manager.shutdown()


def _init_worker(config: DatasetConfig, progress, parent: int) -> None:
    global _WORKER, _PROGRESS
    die_with_parent(parent)
    _WORKER = ShardGenerator(config)
    _PROGRESS = progress


def _worker_shard(out: str, shard: int) -> ShardRecord:
    assert _WORKER is not None
    return write_generated_shard(
        Path(out), _WORKER, shard, lambda n, pos: _PROGRESS.put((n, pos)) if _PROGRESS is not None else None
    )


# --- the job ------------------------------------------------------------------------------------
def open_manifest(out: Path, config: DatasetConfig) -> Manifest:
    """Load the folder's manifest (resuming) or start a new one; refuse a folder of another dataset."""
    out.mkdir(parents=True, exist_ok=True)
    if (out / "manifest.json").exists():
        manifest = Manifest.load(out)
        current = code_version()
        if manifest.code_version.split("+")[0] != current.split("+")[0]:
            warnings.warn(
                f"{out} was started by code version {manifest.code_version}, this is {current}: "
                "shards of both versions will be mixed",
                stacklevel=2,
            )
        if manifest.config != config:
            raise DatasetError(
                f"{out} holds a dataset with a different config ({manifest.config.digest()} vs "
                f"{config.digest()}); use another --out folder"
            )
        return manifest
    manifest = Manifest(config, code_version())
    manifest.save(out)
    return manifest


def valid_shard_on_disk(out: Path, config: DatasetConfig, index: int) -> ShardRecord | None:
    """The record of a complete shard file of this dataset, or None (missing, foreign or broken)."""
    path = out / shard_name(index)
    if not path.is_file():
        return None
    try:
        header, arrays = read_shard_file(path)
        if header.get("config_digest") != config.digest() or header.get("shard") != index:
            return None
        validate_shard_arrays(arrays, str(path), config.n_points, config.m_points)
    except DatasetError:
        return None
    return shard_record(index, arrays, file_sha256(path))


def recover_shards(out: Path, manifest: Manifest) -> list[int]:
    """Keep finished shards (checksum-verified), adopt complete shards the manifest does not list
    yet (a killed run, or cluster tasks), delete temporaries and broken files; return what is left."""
    for tmp in out.glob(".shard_*"):
        tmp.unlink(missing_ok=True)
    todo = []
    for index in range(manifest.config.num_shards):
        path = out / shard_name(index)
        record = manifest.shards.get(index)
        if record is not None and path.is_file() and file_sha256(path) == record.sha256:
            continue
        manifest.shards.pop(index, None)
        adopted = valid_shard_on_disk(out, manifest.config, index)
        if adopted is not None:
            manifest.shards[index] = adopted
            continue
        path.unlink(missing_ok=True)
        todo.append(index)
    manifest.save(out)
    return todo


def generate_dataset(
    config: DatasetConfig,
    out: str | Path,
    workers: int = 1,
    progress: bool = True,
    shards: list[int] | None = None,
) -> Manifest:
    """Generate (or finish) the dataset in `out` and return its manifest.

    With `shards`, this is one task of a cluster job: it writes only those shard files (skipping
    ones already complete) and leaves the manifest alone, so many tasks can share one folder; a
    final run without `shards` adopts them all into the manifest and generates whatever is missing.
    """
    out = Path(out)
    manifest = open_manifest(out, config)
    if shards is not None:
        bad = [s for s in shards if not 0 <= s < config.num_shards]
        if bad:
            raise DatasetError(f"shard indices {bad} outside 0..{config.num_shards - 1}")
        todo = [s for s in sorted(set(shards)) if valid_shard_on_disk(out, config, s) is None]
    else:
        todo = recover_shards(out, manifest)
    total_scenes = sum(len(config.shard_scenes(s)) for s in todo)
    bar = tqdm(
        total=total_scenes,
        unit="scene",
        disable=not progress,
        dynamic_ncols=True,
        desc=f"{config.labels} data",
    )
    counts = {"trials": 0, "positives": 0}
    t0 = time.perf_counter()

    def on_scene(n: int, pos: int) -> None:
        counts["trials"] += n
        counts["positives"] += pos
        elapsed = max(time.perf_counter() - t0, 1e-9)
        bar.set_postfix(
            scenes_s=f"{(bar.n + 1) / elapsed:.2f}",
            trials_s=f"{counts['trials'] / elapsed:.1f}",
            pos_rate=f"{counts['positives'] / max(counts['trials'], 1):.2f}",
            refresh=False,
        )
        bar.update(1)

    def record(rec: ShardRecord) -> None:
        if shards is None:
            manifest.shards[rec.index] = rec
            manifest.save(out)

    try:
        if workers <= 1 or len(todo) <= 1:
            generator = ShardGenerator(config) if todo else None
            for shard in todo:
                record(write_generated_shard(out, generator, shard, on_scene))
        else:
            ctx = mp.get_context("spawn")  # SAPIEN and PhysX do not survive fork
            with single_threaded_children(), _started_manager(ctx) as mgr:
                progress_q = mgr.Queue()
                with ProcessPoolExecutor(
                    max_workers=min(workers, len(todo)),
                    mp_context=ctx,
                    initializer=_init_worker,
                    initargs=(config, progress_q, os.getpid()),
                ) as pool:
                    pending = {pool.submit(_worker_shard, str(out), s) for s in todo}
                    while pending:
                        done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                        _drain(progress_q, on_scene)
                        for fut in done:
                            record(fut.result())
                    _drain(progress_q, on_scene)
    finally:
        bar.close()
    return manifest


# One worker alone keeps ~1.6 cores busy (lavapipe's render threads, BLAS); with several workers
# those threads only fight each other, so each worker gets one thread of each kind.
WORKER_THREAD_VARS = ("LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def single_threaded_children():
    """Spawned children inherit one-thread settings (the user's own settings win)."""
    saved = {k: os.environ.get(k) for k in WORKER_THREAD_VARS}
    for key in WORKER_THREAD_VARS:
        os.environ.setdefault(key, "1")
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _drain(q, on_scene) -> None:
    while True:
        try:
            n, pos = q.get_nowait()
        except queue.Empty:
            return
        on_scene(n, pos)
