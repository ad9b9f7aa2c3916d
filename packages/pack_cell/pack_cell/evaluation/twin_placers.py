"""Placers that check candidates in the box's twin before the drop, and what the twin got right.

``developed+twin``: the model proposes, the twin checks its candidates and its own places in the
order of the rule's packing preference (the cell with ``verify`` on, ``verify_rank`` packing).
``developed+twin/network``: the network's best first, the twin's places only when none passes
(``verify_rank`` network): what the packing order adds.
``proposals+twin``: the same checks over candidates drawn without any model (uniform positions
inside the walls, the cell's yaws), in their draw order first: what the learned ranking buys.
All keep the cell's own record of the box (the reset's names, their releases) and nothing else of
the simulator.

For the twin's fidelity, every candidate the twin checked is also dropped in the simulator (a
trial that leaves the world as it was: the evaluation may read the ground truth, the twin does
not) and judged the same way; the rows carry both verdicts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from pack_affordance.inference.defaults import DEFAULT_SETTINGS, PlacementSettings
from pack_affordance.inference.predictor import AffordancePredictor
from pack_cell.evaluation.placers import ModelPlacer, Placement
from pack_cell.judgement import judge_placement
from pack_cell.placement_loop import Prediction, Verification
from pack_cell.sim_cell import SimCell
from pack_cell.verification import TwinVerifier, VerifyConfig
from pack_msgs_py.payloads import PlacementCandidate
from pack_sim.geometry import footprint_half_extents
from pack_sim.packing_sim import PackingSim
from pack_sim.plausibility import SceneItem

EVAL_VERIFY = VerifyConfig(budget_s=math.inf, fallback_budget_s=math.inf)
"""The cell's verification bounded by counts alone (k, fallback_k), not seconds: a row is then the
same on every rerun and on a busy machine; bench_cell measures the time the checks take."""
NETWORK_FIRST = replace(EVAL_VERIFY, rank="network")
"""The same, checking the candidates' own order first (the network's, or the proposals' draw) and
the twin's places only when none passes: what the packing preference adds."""


def sim_verdicts(sim: PackingSim, item: str, verification: Verification) -> list[dict]:
    """Each checked candidate's drop in the simulator, judged as the evaluation judges (before the
    real drop: the world is left as it was), beside the twin's verdict."""
    spec, box = sim.library.spec(item), sim.world.box
    scene = [SceneItem.from_state(s) for s in sim.item_states()]
    out = []
    for x, y, yaw, accepted, clause in verification.verdicts:
        outcome = sim.trial(item, x, y, yaw)
        outside = sim.outside_reason(outcome) or ""
        j = judge_placement(spec, (x, y), {**outcome.to_dict(), "outside": outside}, scene, box)
        sim_clause = "unstable" if not outcome.stable and not outside else j.clause
        out.append(
            {
                "x": round(x, 4),
                "y": round(y, 4),
                "yaw": round(yaw, 4),
                "twin_accepted": accepted,
                "twin_clause": clause,
                "sim_success": bool(outcome.stable and j.plausible),
                "sim_clause": sim_clause,
            }
        )
    return out


class _FidelityVerifier(TwinVerifier):
    """The cell's verifier, which also has the simulator judge every candidate the twin checked."""

    def __init__(self, sim: PackingSim, config: VerifyConfig) -> None:
        super().__init__(sim.library, sim.world.box, config)
        self.sim = sim
        self.checks: list[dict] = []

    def choose(self, name: str, prediction: Prediction) -> Verification:
        verification = super().choose(name, prediction)
        self.checks = sim_verdicts(self.sim, name, verification)
        return verification


class VerifiedModelPlacer(ModelPlacer):
    """The model ranks, the twin checks (the cell with ``verify``)."""

    def __init__(
        self,
        name: str,
        predictor: AffordancePredictor,
        settings: PlacementSettings = DEFAULT_SETTINGS,
        retries: int = 0,
        verify: VerifyConfig = EVAL_VERIFY,
    ) -> None:
        super().__init__(name, predictor, settings, retries)
        self.verify = verify
        self._verifier: _FidelityVerifier | None = None
        self._reset: tuple[str, ...] = ()

    def begin(self, items: Sequence[str]) -> None:
        self._reset = tuple(items)
        if self._verifier is not None:
            self._verifier.record.reset(self._reset)

    def verifier(self, sim: PackingSim) -> _FidelityVerifier:
        if self._verifier is None or self._verifier.sim is not sim:
            self._verifier = _FidelityVerifier(sim, self.verify)
            self._verifier.record.reset(self._reset)
        return self._verifier

    def cell(self, sim: PackingSim) -> SimCell:
        return SimCell(sim, self.predictor, self.settings)

    def place(self, sim: PackingSim, item: str, seed: int) -> Placement:
        verifier = self.verifier(sim)
        verifier.last, verifier.checks = None, []
        placement = self.place_with(sim, self.cell(sim), item, seed, verifier)
        return replace(placement, twin=_twin_row(verifier.last, verifier.checks))


class ProposalCell(SimCell):
    """An in-process cell whose 'prediction' is ``k`` seeded uniform proposals inside the walls
    (no model): the baseline for what the learned ranking buys the twin."""

    def __init__(self, sim: PackingSim, k: int, settings: PlacementSettings = DEFAULT_SETTINGS) -> None:
        super().__init__(sim, None, settings)  # type: ignore[arg-type]
        self.k = k

    def predict(self, name: str, request_id: str, seed: int) -> Prediction:
        cloud = self.sim.observe(seed=seed, instances=False).cloud
        rng = np.random.default_rng(seed)
        spec, box = self.item_spec(name), self.box
        candidates = []
        for _ in range(self.k):
            yaw = float(rng.choice(self.settings.yaws))
            hx, hy = footprint_half_extents(spec.size, yaw)
            mx, my = (
                max(box.half_x - hx - self.settings.wall_margin, 0.0),
                max(box.half_y - hy - self.settings.wall_margin, 0.0),
            )
            x, y = float(rng.uniform(-mx, mx)), float(rng.uniform(-my, my))
            candidates.append(PlacementCandidate(x=x, y=y, z=0.0, yaw=yaw, score=0.0))
        return Prediction(tuple(candidates), 0.0, 0.0, "proposals", None, cloud.rgb, cloud.xyz)


class ProposalTwinPlacer(VerifiedModelPlacer):
    """Uniform proposals, checked by the twin with the same budget of checks."""

    def __init__(
        self,
        name: str = "proposals+twin",
        settings: PlacementSettings = DEFAULT_SETTINGS,
        verify: VerifyConfig = EVAL_VERIFY,
    ) -> None:
        super().__init__(name, None, settings, 0, verify)  # type: ignore[arg-type]

    def cell(self, sim: PackingSim) -> SimCell:
        return ProposalCell(sim, self.verify.k, self.settings)


def _twin_row(verification: Verification | None, checks: list[dict]) -> dict:
    if verification is None:
        return {}
    return {
        "checked": verification.checked,
        "chosen_rank": verification.chosen_rank,
        "rule_checked": verification.rule_checked,
        "source": verification.source,
        "accepted": verification.accepted,
        "clause": verification.clause,
        "checks": checks,  # no timings: a row is the same on every rerun (bench_cell times the twin)
    }


def fidelity(rows: Sequence[dict]) -> dict:
    """Over every candidate the twin checked: its accept / reject against the simulator's judgement
    of the same drop (a confusion table), accept precision, and disagreements by clause."""
    checks = [c for r in rows for c in (r.get("twin") or {}).get("checks", [])]
    table = {"tp": 0, "fp": 0, "fn": 0, "tn": 0}
    by_clause: dict[str, int] = {}
    for c in checks:
        key = ("t" if c["twin_accepted"] == c["sim_success"] else "f") + ("p" if c["twin_accepted"] else "n")
        table[key] += 1
        if c["twin_accepted"] != c["sim_success"]:
            what = f"twin {c['twin_clause']} / sim {c['sim_clause']}"
            by_clause[what] = by_clause.get(what, 0) + 1
    accepted = table["tp"] + table["fp"]
    return {
        "checks": len(checks),
        "confusion": table,
        "accept_precision": table["tp"] / accepted if accepted else math.nan,
        "disagreements": dict(sorted(by_clause.items(), key=lambda kv: -kv[1])),
    }


CHECK_COUNTS = (1, 2, 4, 8, 16)
"""Numbers of checks the success-against-checks figure shows (up to the verifier's k)."""


def success_after(checks: Sequence[dict], n: int) -> bool:
    """Whether the placement would have succeeded had the twin checked at most ``n`` candidates:
    the first accepted among them, else the best (the drops are the simulator's verdicts of the
    same candidates on the same box, so this needs no further simulation)."""
    if not checks:
        return False
    chosen = next((c for c in checks[:n] if c["twin_accepted"]), checks[0])
    return bool(chosen["sim_success"])


def fidelity_table_rows(by_placer: dict[str, Sequence[dict]]) -> list[list]:
    """One table row per twin placer: checks, the confusion table, accept precision, disagreements."""
    out = []
    for name, rows in by_placer.items():
        f = fidelity(rows)
        c = f["confusion"]
        precision = "n.a." if math.isnan(f["accept_precision"]) else f"{100 * f['accept_precision']:.1f} %"
        worst = ", ".join(f"{k} x{v}" for k, v in list(f["disagreements"].items())[:6]) or "none"
        out.append([name, f["checks"], c["tp"], c["fp"], c["fn"], c["tn"], precision, worst])
    return out


FIDELITY_COLUMNS = [
    "placer",
    "candidates checked",
    "twin accepts, sim right",
    "twin accepts, sim wrong",
    "twin rejects, sim right",
    "twin rejects, sim wrong",
    "accept precision",
    "disagreements (twin clause / sim clause)",
]
FIDELITY_NOTE = (
    "Every candidate the twin checked was also dropped in the simulator on the same box (a trial that "
    "leaves the world as it was) and judged the same way. Accept precision: of the candidates the twin "
    "accepted, the share the simulator judged stable and plausible."
)
