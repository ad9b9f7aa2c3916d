"""The evaluation's numbers: MS/MD with the thesis's special case, cluster centres, intervals.

MS / MD (thesis eq. 3.1-3.2): the xy distance from a position to the nearest centre of a scene
item of the same / the other hard-soft class; None ('n.a.') where the box holds no such item.
Special case (thesis 3.3): a soft item may go on hard stackable items, so for a soft acting item
those count as the same class (the thesis, with only stackable hard items in the box, counts
"all scene objects as the same class", and MD becomes n.a.).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pack_sim.plausibility import SceneItem


@dataclass(frozen=True)
class Distances:
    ms: float | None
    md: float | None
    special_case: bool  # hard stackable items counted as the soft acting item's class

    @property
    def ms_lt_md(self) -> bool | None:
        return None if self.ms is None or self.md is None else self.ms < self.md


def nearest_of_each_class(
    xy: Sequence[float], hard: bool, scene: Sequence[SceneItem]
) -> tuple[SceneItem | None, SceneItem | None, bool]:
    """(nearest same-class item, nearest other-class item, special case applied) for a position."""
    p = np.asarray(xy[:2], float)
    special = not hard and any(s.hard and s.stackable for s in scene)

    def same_class(s: SceneItem) -> bool:
        return s.hard == hard or (special and s.hard and s.stackable)

    def nearest(items: list[SceneItem]) -> SceneItem | None:
        return min(items, key=lambda s: float(np.linalg.norm(p - np.asarray(s.position[:2]))), default=None)

    same = nearest([s for s in scene if same_class(s)])
    other = nearest([s for s in scene if not same_class(s)])
    return same, other, special


def ms_md(xy: Sequence[float], hard: bool, scene: Sequence[SceneItem]) -> Distances:
    """MS / MD of a position for an acting item of class ``hard`` among ``scene`` (special case
    applied)."""
    same, other, special = nearest_of_each_class(xy, hard, scene)

    def dist(s: SceneItem | None) -> float | None:
        return None if s is None else float(math.dist(xy[:2], s.position[:2]))

    return Distances(dist(same), dist(other), special)


def after_all_ms_md(items: Sequence[SceneItem]) -> list[Distances]:
    """Each item's MS / MD against all the other items where they finally lie (thesis tables 3.7-3.8)."""
    return [
        ms_md(it.position, it.hard, [o for j, o in enumerate(items) if j != i]) for i, it in enumerate(items)
    ]


@dataclass(frozen=True)
class ClusterCentres:
    hard: tuple[float, float] | None
    soft: tuple[float, float] | None

    @property
    def separation(self) -> float | None:
        """Distance between the hard and the soft centre (larger: classes kept apart)."""
        if self.hard is None or self.soft is None:
            return None
        return float(math.dist(self.hard, self.soft))


def cluster_centres(items: Sequence[SceneItem]) -> ClusterCentres:
    """Mean xy of the hard and of the soft items (thesis 3.6, figure 3.12)."""

    def centre(group: list[SceneItem]) -> tuple[float, float] | None:
        if not group:
            return None
        xy = np.mean([s.position[:2] for s in group], axis=0)
        return float(xy[0]), float(xy[1])

    return ClusterCentres(centre([s for s in items if s.hard]), centre([s for s in items if not s.hard]))


def mean_sd(values: Sequence[float | None]) -> tuple[float | None, float | None, int]:
    """(mean, sample SD, n) over the defined values; SD None below two values."""
    v = [float(x) for x in values if x is not None and not math.isnan(x)]
    if not v:
        return None, None, 0
    return float(np.mean(v)), (float(np.std(v, ddof=1)) if len(v) > 1 else None), len(v)


Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion (good at small n and near 0 or 1)."""
    if n <= 0:
        raise ValueError("a rate needs at least one trial")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes}")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def difference_interval(k1: int, n1: int, k2: int, n2: int, z: float = Z95) -> tuple[float, float, float]:
    """(p1 - p2, low, high): Newcombe's hybrid score interval for a difference of two proportions."""
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson_interval(k1, n1, z)
    l2, u2 = wilson_interval(k2, n2, z)
    d = p1 - p2
    low = d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    high = d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
    return d, max(-1.0, low), min(1.0, high)


def mean_interval(values: Sequence[float], z: float = Z95) -> tuple[float, float, float]:
    """(mean, low, high): normal-approximation 95 % interval of a mean (for counts over many runs)."""
    v = np.asarray(values, float)
    if len(v) == 0:
        raise ValueError("a mean needs at least one value")
    m = float(v.mean())
    half = z * float(v.std(ddof=1)) / math.sqrt(len(v)) if len(v) > 1 else 0.0
    return m, m - half, m + half
