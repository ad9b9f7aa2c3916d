"""The evaluation's statistics: after-all MS/MD, cluster centres, means and 95 % intervals.

MS / MD itself (thesis eq. 3.1-3.2, with the special case of thesis 3.3 where a soft item rests
on a hard stackable item) is ``pack_sim.plausibility.ms_md``, the one implementation the rule and
the packer use too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pack_sim.geometry import footprint_gap
from pack_sim.plausibility import Distances, SceneItem, ms_md, special_case_applies


def resting_on(item: SceneItem, others: Sequence[SceneItem], tolerance: float = 0.01) -> tuple[str, ...]:
    """The instances ``item`` rests on where the items finally lie: those under its footprint whose
    top is within ``tolerance`` of its bottom (("floor",) if none)."""
    bottom = item.position[2]
    under = tuple(
        o.instance
        for o in others
        if abs(o.position[2] + o.size[2] - bottom) <= tolerance
        and footprint_gap(item.corners, o.corners) == 0.0
    )
    return under or ("floor",)


def after_all_ms_md(items: Sequence[SceneItem]) -> list[Distances]:
    """Each item's MS / MD against all the other items where they finally lie (thesis tables 3.7-3.8),
    with the special case for a soft item resting on a hard stackable one."""
    out = []
    for i, it in enumerate(items):
        others = [o for j, o in enumerate(items) if j != i]
        special = special_case_applies(it.hard, resting_on(it, others), others)
        out.append(ms_md(it.position, it.hard, others, special_case=special))
    return out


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
    # The interval always holds p; at p = 0 or 1 rounding could put a bound a hair inside it.
    return min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half))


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
