"""Checking the network's best candidates in the box's twin before the robot moves.

The network ranks; the twin (``pack_cell.twin``) checks. For each item the placement loop hands
the prediction to a ``TwinVerifier``: it builds one twin of the box from the prediction's scene
cloud and the cell's own record (``BoxRecord``), checks up to ``k`` candidates best first within
``budget_s`` seconds, and names the one to execute: the first the twin accepts, else the
best-scoring one (the report then says that none was accepted). After every release the cell
leaves in the box, the loop tells the verifier, so its record follows the box.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

from pack_cell.box_record import BoxRecord
from pack_cell.placement_loop import Prediction, Verification
from pack_cell.twin import BoxTwin, TwinConfig, TwinVerdict, release_instance, reset_instance
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.payloads import PlacementCandidate
from pack_sim.assets.item_library import ItemLibrary

VERIFY_K = 16
"""Candidates the twin may check per item (the packer's ``verify_k``)."""
VERIFY_BUDGET_S = 1.0
"""Seconds of checks per item after which the best checked so far is taken (``verify_budget_s``)."""
VERIFY_MIN_DISTANCE = 0.05
"""m in xy between two candidates the twin checks (``verify_min_distance``): wider than the top k's
spacing, so that the checks spread over the box's places rather than around one peak."""


@dataclass(frozen=True)
class VerifyConfig:
    k: int = VERIFY_K
    budget_s: float = VERIFY_BUDGET_S
    min_distance: float = VERIFY_MIN_DISTANCE

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ValueError(f"verify_k must be >= 1, got {self.k}")
        if not (self.budget_s > 0 and math.isfinite(self.budget_s)):
            raise ValueError(f"verify_budget_s must be a positive number of seconds, got {self.budget_s}")
        if not (self.min_distance >= 0 and math.isfinite(self.min_distance)):
            raise ValueError(f"verify_min_distance must be a distance >= 0 m, got {self.min_distance}")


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
        """Check the prediction's candidates in a twin of the box; the one to execute."""
        if prediction.scene_xyz is None:
            raise ValueError("verification needs the scene cloud the prediction was made on")
        t0 = time.perf_counter()
        hints = self._hints()
        twin = BoxTwin.build(
            prediction.scene_xyz, self.record, self.library, self.box, self.twin_config, hints
        )
        self.last_twin = twin
        candidates = self.candidates(prediction)
        verdicts = twin.check_all(name, [(c.x, c.y, c.yaw) for c in candidates], self.config.budget_s)
        chosen = next((i for i, v in enumerate(verdicts) if v.accepted), 0)
        self.last = verification_of(
            candidates[chosen], verdicts, chosen, twin.build_s, time.perf_counter() - t0
        )
        return self.last

    def candidates(self, prediction: Prediction) -> tuple[PlacementCandidate, ...]:
        """What the twin checks, best first: the heatmap's best ``k`` places, ``min_distance``
        apart (each at its best yaw), where the prediction has its heatmap; else its candidates."""
        if prediction.heatmap is not None:
            return prediction.heatmap.candidates(self.config.k, self.config.min_distance)
        return prediction.candidates[: self.config.k]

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
    )
