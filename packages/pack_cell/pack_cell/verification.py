"""Checking the network's best candidates in the box's twin before the robot moves.

The network proposes and ranks, the twin (``pack_cell.twin``) checks. For each item the placement
loop hands the prediction to a ``TwinVerifier``: it builds one twin of the box from the
prediction's scene cloud and the cell's own record (``BoxRecord``), checks up to ``k`` candidates
best first within ``budget_s`` seconds, and names the one to execute: the first the twin accepts.

Two kinds of candidate: the network's best distinct places, and the twin's own, the places its
plausibility rule accepts in the twin's world (``pack_sim.rule_places``: corners, free floor, the
tops of stackable items; the evaluation oracle's enumeration, on the twin instead of the
simulator). With ``rank`` "packing" (the default) both are checked in the order of the rule's
packing preference at their expected rest: stacked on its kind, tight beside its class, a corner,
far from the other class. Measured on the evaluation's orders, the network's own order fills the
box loosely: its best place is plausible for this item, but late in an order no floor is left for
a box (docs/twin.md). With "network" the network's best are checked first and the twin's places
only when none passes (up to ``fallback_k`` within ``fallback_budget_s``: the same fallback after
a "packing" pass that passed nothing). If none is accepted, the first checked is executed and the
report says so. After every release the cell leaves in the box, the loop tells the verifier, so
its record follows the box.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pack_cell.box_record import BoxRecord
from pack_cell.placement_loop import Prediction, Verification
from pack_cell.twin import BoxTwin, TwinConfig, TwinVerdict, release_instance, reset_instance
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.payloads import PlacementCandidate
from pack_sim.assets.item_library import ItemLibrary
from pack_sim.assets.item_spec import ItemSpec
from pack_sim.rule_places import rule_place, rule_places

if TYPE_CHECKING:
    from pack_affordance.inference.heatmap import Heatmap

VERIFY_K = 16
"""Candidates the twin may check per item (the packer's ``verify_k``)."""
VERIFY_BUDGET_S = 1.0
"""Seconds of checks per item after which the best checked so far is taken (``verify_budget_s``)."""
VERIFY_MIN_DISTANCE = 0.05
"""m in xy between two candidates the twin checks (``verify_min_distance``): wider than the top k's
spacing, so that the checks spread over the box's places rather than around one peak."""
VERIFY_FALLBACK_K = 24
"""Places of the twin's own rule it may check when it accepts none of the network's
(``verify_fallback_k``; 0: none, the network's best is executed)."""
VERIFY_FALLBACK_BUDGET_S = 2.0
"""Seconds of those checks per item (``verify_fallback_budget_s``)."""
PLACE_SPACING = 0.02
"""m in xy between two places checked at the same yaw: the rule's floor grid is 1 cm, and its best
places crowd beside one item."""
VERIFY_RANK = "packing"
"""The order of the checks (``verify_rank``): "packing" ranks the network's candidates and the twin's
rule places together by the rule's packing preference at their expected rest (stacked on its kind,
then tight beside its class, a corner, far from the other class), so that the box fills from the
walls and keeps floor for the order's later items; "network" checks the network's best first and
the rule places only when none passes."""
RANKS = ("packing", "network")


@dataclass(frozen=True)
class VerifyConfig:
    k: int = VERIFY_K
    budget_s: float = VERIFY_BUDGET_S
    min_distance: float = VERIFY_MIN_DISTANCE
    fallback_k: int = VERIFY_FALLBACK_K
    fallback_budget_s: float = VERIFY_FALLBACK_BUDGET_S
    rank: str = VERIFY_RANK

    def __post_init__(self) -> None:
        if self.rank not in RANKS:
            raise ValueError(f"verify_rank must be one of {', '.join(RANKS)}, got {self.rank!r}")
        if self.k < 1:
            raise ValueError(f"verify_k must be >= 1, got {self.k}")
        if not self.budget_s > 0:  # inf: bounded by k alone (NaN fails too)
            raise ValueError(f"verify_budget_s must be a positive number of seconds, got {self.budget_s}")
        if not (self.min_distance >= 0 and math.isfinite(self.min_distance)):
            raise ValueError(f"verify_min_distance must be a distance >= 0 m, got {self.min_distance}")
        if self.fallback_k < 0:
            raise ValueError(f"verify_fallback_k must be >= 0, got {self.fallback_k}")
        if not self.fallback_budget_s > 0:
            raise ValueError(
                f"verify_fallback_budget_s must be a positive number of seconds, got {self.fallback_budget_s}"
            )


class TwinVerifier:
    """The placement loop's verifier: a twin per item from the scene cloud and the record."""

    def __init__(
        self,
        library: ItemLibrary,
        box: BoxSpec,
        config: VerifyConfig = VerifyConfig(),  # noqa: B008 - frozen
        twin_config: TwinConfig = TwinConfig(),  # noqa: B008 - frozen
        record: BoxRecord | None = None,
    ) -> None:
        self.library, self.box, self.config, self.twin_config = library, box, config, twin_config
        self.record = record if record is not None else BoxRecord()
        self.last_twin: BoxTwin | None = None
        self.last: Verification | None = None  # the last choice (a drop that ended the box has no step)

    def choose(self, name: str, prediction: Prediction) -> Verification:
        """Check candidates in a twin of the box (the module docstring); the one to execute."""
        if prediction.scene_xyz is None:
            raise ValueError("verification needs the scene cloud the prediction was made on")
        t0 = time.perf_counter()
        hints = self._hints()
        twin = BoxTwin.build(
            prediction.scene_xyz, self.record, self.library, self.box, self.twin_config, hints
        )
        self.last_twin = twin
        spec, config = self.library.spec(name), self.config
        network = [_Candidate(c, "network") for c in self.candidates(prediction)]
        places: list[_Candidate] | None = None  # the twin's own: enumerated only where needed
        if config.rank == "packing":
            places = self.rule_candidates(twin, spec, prediction)
            first = _spaced(sorted(network + places, key=lambda c: c.key(twin, spec)), [], config.k)
        else:
            first = network
        verdicts = twin.check_all(name, [c.xyyaw for c in first], config.budget_s)
        checked = first[: len(verdicts)]
        if not any(v.accepted for v in verdicts) and config.fallback_k:
            if places is None:
                places = self.rule_candidates(twin, spec, prediction)
            rest = _spaced([c for c in places if c not in checked], checked, config.fallback_k)
            verdicts += twin.check_all(name, [c.xyyaw for c in rest], config.fallback_budget_s)
            checked += rest[: len(verdicts) - len(checked)]
        chosen = next((i for i, v in enumerate(verdicts) if v.accepted), 0)
        self.last = verification_of(
            checked[chosen].candidate,
            verdicts,
            chosen,
            twin.build_s,
            time.perf_counter() - t0,
            rule_checked=sum(c.source == "rule" for c in checked),
            source=checked[chosen].source,
        )
        return self.last

    def candidates(self, prediction: Prediction) -> tuple[PlacementCandidate, ...]:
        """The network's, best first: the heatmap's best ``k`` places, ``min_distance`` apart
        (each at its best yaw), where the prediction has its heatmap; else its candidates."""
        if prediction.heatmap is not None:
            return prediction.heatmap.candidates(self.config.k, self.config.min_distance)
        return prediction.candidates[: self.config.k]

    def rule_candidates(self, twin: BoxTwin, spec: ItemSpec, prediction: Prediction) -> list[_Candidate]:
        """The twin's own, best first by the rule's preference: places its rule accepts in the
        twin's world at the network's yaws, ``PLACE_SPACING`` apart, each scored by the heatmap at
        its nearest scene point (for the report)."""
        heatmap = prediction.heatmap
        yaws = tuple(heatmap.yaws) if heatmap is not None else tuple({c.yaw for c in prediction.candidates})
        out = [
            _Candidate(
                PlacementCandidate(x=p.x, y=p.y, z=0.0, yaw=p.yaw, score=_score_at(heatmap, p.x, p.y)),
                "rule",
                p.key,
            )
            for p in rule_places(twin.world, spec, twin.scene_items, yaws)
        ]
        return _spaced(out, [], len(out))

    def released(self, name: str, x: float, y: float, yaw: float) -> None:
        self.record.release(name, x, y, yaw)

    def _hints(self) -> dict:
        """Where the last twin of this box located its items: the next twin refines them from
        there. None after a reset (the record starts again, so does what was located)."""
        twin = self.last_twin
        if twin is None or len(twin.located) > self.record.count:
            return {}
        names = {loc.instance: loc.name for loc in twin.located}
        current = {reset_instance(n, k): n for k, n in enumerate(self.record.reset_items)}
        current |= {release_instance(r.name, k): r.name for k, r in enumerate(self.record.releases)}
        if any(current.get(i) != n for i, n in names.items()):
            return {}
        return {loc.instance: loc.pose for loc in twin.located}


def verification_of(
    candidate: PlacementCandidate,
    verdicts: Sequence[TwinVerdict],
    chosen: int,
    build_s: float,
    seconds: float,
    rule_checked: int = 0,
    source: str = "network",
) -> Verification:
    """The loop's plain record of what the twin said (no twin objects: it goes into reports)."""
    v = verdicts[chosen]
    return Verification(
        chosen=candidate,
        checked=len(verdicts),
        chosen_rank=chosen + 1,
        accepted=v.accepted,
        clause=v.clause,
        reason=v.reason,
        verdicts=tuple((w.x, w.y, w.yaw, w.accepted, w.clause) for w in verdicts),
        build_s=build_s,
        seconds=seconds,
        rule_checked=rule_checked,
        source=source,
    )


@dataclass
class _Candidate:
    """A candidate to check, where it came from, and its packing preference (lazily judged)."""

    candidate: PlacementCandidate
    source: str  # "network" or "rule"
    rule_key: tuple[int, float] | None = None

    @property
    def xyyaw(self) -> tuple[float, float, float]:
        return self.candidate.x, self.candidate.y, self.candidate.yaw

    def key(self, twin: BoxTwin, spec: ItemSpec) -> tuple[int, float]:
        """The rule's preference at the expected rest in the twin (a place the rule refuses last)."""
        if self.rule_key is None:
            place = rule_place(twin.world, spec, twin.scene_items, *self.xyyaw)
            self.rule_key = place.key if place is not None else REFUSED
        return self.rule_key


REFUSED = (9, 0.0)
"""The packing preference of a place the rule refuses at its expected rest (after every other)."""


def _spaced(candidates: Sequence[_Candidate], taken: Sequence[_Candidate], n: int) -> list[_Candidate]:
    """Up to ``n`` of the candidates, in order, none within ``PLACE_SPACING`` (xy, same yaw) of one
    kept or taken before it."""
    kept: list[_Candidate] = []
    for c in candidates:
        if len(kept) == n:
            break
        x, y, yaw = c.xyyaw
        if not any(
            abs(yaw - o.candidate.yaw) < 1e-6
            and math.hypot(x - o.candidate.x, y - o.candidate.y) < PLACE_SPACING
            for o in (*taken, *kept)
        ):
            kept.append(c)
    return kept


def _score_at(heatmap: Heatmap | None, x: float, y: float) -> float:
    """The heatmap's score at the scene point nearest (x, y) in xy (0 without a heatmap)."""
    if heatmap is None or not len(heatmap.xyz):
        return 0.0
    d = (heatmap.xyz[:, 0] - x) ** 2 + (heatmap.xyz[:, 1] - y) ** 2
    return float(heatmap.scores[int(d.argmin())])
