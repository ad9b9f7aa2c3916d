"""Dense inference: an affordance heatmap over every scene point, the best position, the top k.

k query points are picked on the scene by farthest point sampling and scored (for each requested
yaw); their logits are interpolated back to all n scene points (three nearest queries, inverse
distance) and squashed by the sigmoid. Where several yaws are scored, each point keeps its best.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pack_affordance.checkpoint import load_checkpoint
from pack_affordance.model import AffordanceNet, input_features
from pack_affordance.point_ops import farthest_point_sample, gather_points, three_nn_interpolate
from pack_msgs_py.payloads import PlacementCandidate


class CloudInputError(ValueError):
    """A scene or item cloud the network cannot score (empty, NaN, wrong shape)."""


@dataclass
class Heatmap:
    xyz: np.ndarray  # (n, 3) the scene points, box frame
    scores: np.ndarray  # (n,) affordance in [0, 1] (best over the yaws)
    yaw_index: np.ndarray  # (n,) which yaw gave each point its score
    yaws: np.ndarray  # (Y,) the yaws scored (rad)
    query_index: np.ndarray  # (k,) scene points that were scored directly
    query_scores: np.ndarray  # (Y, k)

    @classmethod
    def from_point_scores(cls, xyz: np.ndarray, scores: np.ndarray, yaw: np.ndarray) -> Heatmap:
        """A heatmap rebuilt from per-point score and best yaw (what the heatmap cloud carries)."""
        yaws, yaw_index = np.unique(np.asarray(yaw, np.float64), return_inverse=True)
        return cls(
            np.asarray(xyz, np.float32),
            np.asarray(scores, np.float32),
            yaw_index.reshape(-1),
            yaws,
            np.empty(0, np.int64),
            np.empty((len(yaws), 0), np.float32),
        )

    @property
    def best_index(self) -> int:
        return int(np.argmax(self.scores))

    @property
    def best_xyz(self) -> np.ndarray:
        return self.xyz[self.best_index]

    @property
    def best_score(self) -> float:
        return float(self.scores[self.best_index])

    @property
    def best_yaw(self) -> float:
        return float(self.yaws[self.yaw_index[self.best_index]])

    def top_k(self, k: int, min_distance: float = 0.03) -> np.ndarray:
        """Indices of up to k best points, each at least min_distance (m, in xy) from better ones."""
        return top_k_positions(self.xyz, self.scores, k, min_distance)

    def candidates(self, k: int, min_distance: float = 0.03) -> tuple[PlacementCandidate, ...]:
        """The top k as placement candidates (position, best yaw, score), best first: the one
        heatmap-to-candidate step of the affordance node, the in-process cell and the evaluation."""
        return tuple(
            PlacementCandidate(
                x=float(self.xyz[i, 0]),
                y=float(self.xyz[i, 1]),
                z=float(self.xyz[i, 2]),
                yaw=float(self.yaws[self.yaw_index[i]]),
                score=float(self.scores[i]),
            )
            for i in self.top_k(k, min_distance)
        )

    def best_json(self, k: int = 5, min_distance: float = 0.03) -> dict:
        """The best placement and the top k distinct ones, as plain data."""

        def entry(i: int) -> dict:
            return {
                "index": int(i),
                "xyz": [round(float(v), 5) for v in self.xyz[i]],
                "yaw": round(float(self.yaws[self.yaw_index[i]]), 5),
                "score": round(float(self.scores[i]), 5),
            }

        return {"best": entry(self.best_index), "top_k": [entry(i) for i in self.top_k(k, min_distance)]}

    def save_npz(self, path: str | Path) -> Path:
        from pack_msgs_py.cloud_files import atomic_write

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                np.savez(
                    fh,
                    xyz=self.xyz,
                    scores=self.scores,
                    yaw_index=self.yaw_index,
                    yaws=self.yaws,
                    query_index=self.query_index,
                    query_scores=self.query_scores,
                )

        return atomic_write(path, write)


def top_k_positions(xyz: np.ndarray, scores: np.ndarray, k: int, min_distance: float) -> np.ndarray:
    """Greedy non-maximum suppression in xy: best first, skipping points near one already taken."""
    order = np.argsort(-scores, kind="stable")
    taken: list[int] = []
    for i in order:
        if len(taken) == k:
            break
        if all(np.linalg.norm(xyz[i, :2] - xyz[j, :2]) >= min_distance for j in taken):
            taken.append(int(i))
    return np.array(taken, dtype=np.int64)


def check_cloud(xyz: np.ndarray, rgb: np.ndarray | None, what: str, need_rgb: bool) -> None:
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise CloudInputError(f"{what} cloud: xyz must have shape (N, 3), got {xyz.shape}")
    if len(xyz) == 0:
        raise CloudInputError(f"{what} cloud is empty")
    if not np.isfinite(xyz).all():
        raise CloudInputError(
            f"{what} cloud has {int((~np.isfinite(xyz)).any(1).sum())} NaN or infinite points"
        )
    if need_rgb:
        if rgb is None:
            raise CloudInputError(f"{what} cloud has no colours, and this model uses xyz + rgb")
        if np.asarray(rgb).shape != xyz.shape:
            raise CloudInputError(
                f"{what} cloud: rgb shape {np.asarray(rgb).shape} does not match xyz {xyz.shape}"
            )


class Stopwatch:
    """Records the seconds between laps into a dict (or does nothing without one)."""

    def __init__(self, into: dict[str, float] | None):
        self.into, self.t = into, time.perf_counter()

    def lap(self, name: str) -> None:
        if self.into is not None:
            now = time.perf_counter()
            self.into[name] = self.into.get(name, 0.0) + now - self.t
            self.t = now


def subsample(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """k of n indices at random (all of them when n <= k), sorted."""
    return np.arange(n) if n <= k else np.sort(rng.choice(n, size=k, replace=False))


@torch.no_grad()
def dense_affordance(
    model: AffordanceNet,
    scene_xyz: np.ndarray,
    scene_rgb: np.ndarray | None,
    item_xyz: np.ndarray,
    item_rgb: np.ndarray | None,
    yaws: tuple[float, ...] = (0.0,),
    query_points: int | None = None,
    seed: int = 0,
    timings: dict[str, float] | None = None,
) -> Heatmap:
    """Score every scene point for placing the item there (bottom centre at the point).

    Both clouds in the box frame's axes; the item's origin at its bottom centre. Each yaw turns the
    item about z before it is placed. Deterministic for a given seed. `timings`, if given, receives
    the seconds spent in each stage (for benchmarks).
    """
    clock = Stopwatch(timings)
    cfg = model.config
    need_rgb = cfg.features == "xyzrgb"
    check_cloud(scene_xyz, scene_rgb, "scene", need_rgb)
    check_cloud(item_xyz, item_rgb, "item", need_rgb)
    if len(yaws) == 0:
        raise ValueError("need at least one yaw")
    model.eval()
    device = next(model.parameters()).device

    def tensor(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, np.float32), device=device)[None]

    rng = np.random.default_rng(seed)
    sx = tensor(scene_xyz)
    sf = input_features(sx, None if scene_rgb is None else tensor(scene_rgb), cfg.features)
    ipick = subsample(len(item_xyz), cfg.item_points, rng)
    ix = tensor(np.asarray(item_xyz)[ipick])
    irgb = None if item_rgb is None else tensor(np.asarray(item_rgb)[ipick])
    pick = torch.as_tensor(subsample(sx.shape[1], cfg.scene_points, rng), device=device)
    clock.lap("inputs")
    enc, support = model.encode_scene(sx[:, pick], sf[:, pick])
    clock.lap("scene_backbone")
    item = model.item(ix, input_features(ix, irgb, cfg.features))
    clock.lap("item_backbone")
    k = min(query_points or cfg.query_points, sx.shape[1])
    q = farthest_point_sample(sx, k)
    qx, qf = gather_points(sx, q), gather_points(sf, q)
    clock.lap("query_sampling")
    logits = torch.stack(
        [model.score(enc, support, item, qx, qf, torch.full((1, k), float(y), device=device)) for y in yaws]
    )  # (Y, 1, k)
    clock.lap("kernel_scoring")
    ny = len(yaws)
    dense = three_nn_interpolate(sx.expand(ny, -1, -1), qx.expand(ny, -1, -1), logits[:, 0, :, None])
    probs = torch.sigmoid(dense[..., 0])  # (Y, n)
    best, which = probs.max(0)
    clock.lap("interpolation")
    return Heatmap(
        np.asarray(scene_xyz, np.float32),
        best.cpu().numpy(),
        which.cpu().numpy(),
        np.asarray(yaws, np.float64),
        q[0].cpu().numpy(),
        torch.sigmoid(logits[:, 0]).cpu().numpy(),
    )


class AffordancePredictor:
    """A loaded checkpoint, ready to score clouds (what nodes, the packer and notebooks hold)."""

    def __init__(self, checkpoint: str | Path, threads: int | None = None, device: str = "cpu"):
        if threads:
            torch.set_num_threads(threads)
        self.path = Path(checkpoint)
        self.model, self.info = load_checkpoint(self.path)
        self.model.to(torch.device(device))

    @property
    def features(self) -> str:
        return self.model.config.features

    def predict(
        self,
        scene_xyz: np.ndarray,
        scene_rgb: np.ndarray | None,
        item_xyz: np.ndarray,
        item_rgb: np.ndarray | None,
        yaws: tuple[float, ...] = (0.0,),
        seed: int = 0,
    ) -> Heatmap:
        return dense_affordance(self.model, scene_xyz, scene_rgb, item_xyz, item_rgb, yaws, seed=seed)
