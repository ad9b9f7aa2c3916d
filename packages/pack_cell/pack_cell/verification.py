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

from pack_affordance.inference.defaults import TOP_K
from pack_cell.box_record import BoxRecord
from pack_cell.placement_loop import Prediction, Verification
from pack_cell.twin import BoxTwin, TwinConfig, TwinVerdict
from pack_msgs_py.box import BoxSpec
from pack_sim.assets.item_library import ItemLibrary

VERIFY_K = TOP_K
"""Candidates the twin may check per item (the packer's ``verify_k``): all the node proposes."""
VERIFY_BUDGET_S = 1.0
"""Seconds of checks per item after which the best checked so far is taken (``verify_budget_s``)."""


@dataclass(frozen=True)
class VerifyConfig:
    k: int = VERIFY_K
    budget_s: float = VERIFY_BUDGET_S

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ValueError(f"verify_k must be >= 1, got {self.k}")
        if not (self.budget_s > 0 and math.isfinite(self.budget_s)):
            raise ValueError(f"verify_budget_s must be a positive number of seconds, got {self.budget_s}")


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
        candidates = prediction.candidates[: self.config.k]
        verdicts = twin.check_all(name, [(c.x, c.y, c.yaw) for c in candidates], self.config.budget_s)
        chosen = next((i for i, v in enumerate(verdicts) if v.accepted), 0)
        self.last = verification_of(verdicts, chosen, twin.build_s, time.perf_counter() - t0)
        return self.last

    def released(self, name: str, x: float, y: float, yaw: float) -> None:
        self.record.release(name, x, y, yaw)

    def _hints(self) -> dict:
        """Where the last twin of this box located its items: the next twin refines them from
        there. None after a reset (the record starts again, so does what was located)."""
        twin = self.last_twin
        if twin is None or len(twin.located) > self.record.count:
            return {}
        names = {loc.instance: loc.name for loc in twin.located}
        current = {f"{n}#r{k}": n for k, n in enumerate(self.record.reset_items)}
        current |= {f"{r.name}#{k}": r.name for k, r in enumerate(self.record.releases)}
        if any(current.get(i) != n for i, n in names.items()):
            return {}
        return {loc.instance: loc.pose for loc in twin.located}


def verification_of(
    verdicts: Sequence[TwinVerdict], chosen: int, build_s: float, seconds: float
) -> Verification:
    """The loop's plain record of what the twin said (no twin objects: it goes into reports)."""
    v = verdicts[chosen]
    return Verification(
        checked=len(verdicts),
        chosen_rank=chosen + 1,
        accepted=v.accepted,
        clause=v.clause,
        reason=v.reason,
        verdicts=tuple((w.x, w.y, w.yaw, w.accepted, w.clause) for w in verdicts),
        build_s=build_s,
        seconds=seconds,
    )
