"""The affordance heatmap: a score and a best yaw per scene point, and the top k placements.

numpy only (no torch), so a process that only reads, reports or draws heatmaps (the packer node,
figures, reports) does not load the network's libraries. The predictor makes it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pack_affordance.inference.defaults import MIN_DISTANCE, TOP_K
from pack_msgs_py.cloud_files import atomic_write
from pack_msgs_py.payloads import PlacementCandidate


@dataclass
class Heatmap:
    xyz: np.ndarray  # (n, 3) the scene points, box frame
    scores: np.ndarray  # (n,) affordance in [0, 1] (best over the yaws; 0 where none is allowed)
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

    def top_k(self, k: int, min_distance: float = MIN_DISTANCE) -> np.ndarray:
        """Indices of up to k best points, each at least min_distance (m, in xy) from better ones."""
        return top_k_positions(self.xyz, self.scores, k, min_distance)

    def candidates(self, k: int, min_distance: float = MIN_DISTANCE) -> tuple[PlacementCandidate, ...]:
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

    def best_json(self, k: int = TOP_K, min_distance: float = MIN_DISTANCE) -> dict:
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
