"""The evaluation's placements on a Ray cluster: the rates scenes and the whole orders fanned out.

Why Ray, as for data generation (pack_sim.datagen.ray_engine): a rates scene (some placers on one
seeded scene) and a whole order (one placer, one order from an empty box) are independent, seeded
units of work, so a cluster scheduler does the fan-out and this module only says what a task is.
A task builds, once per Ray worker process, the same Evaluation the local run builds (the same
checkpoints, box, catalogue, seed and torch threads) and runs ``rates.rate_scene`` or
``orders.order_run``, the very functions of the local path: the rows come back identical to a
local run with the same --threads. Ray is imported only here.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from pack_affordance.inference.defaults import DEFAULT_SETTINGS, PlacementSettings
from pack_cell.evaluation.experiments import Evaluation
from pack_cell.evaluation.placers import ModelPlacer, OraclePlacer, Placer, RandomStablePlacer
from pack_cell.evaluation.twin_placers import NETWORK_FIRST, ProposalTwinPlacer, VerifiedModelPlacer
from pack_msgs_py.box import BoxSpec

SCENES_PER_TASK = 4
"""Rates scenes per Ray task: a worker's SAPIEN scene and models are reused within and across tasks."""

THREAD_VARS = ("LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class EvalSetup:
    """Everything a worker needs to build the run's Evaluation (plain data: it travels to workers)."""

    developed: str  # checkpoint paths
    baseline: str
    box: BoxSpec
    catalogue: str
    seed: int
    quick: bool
    retries: int  # the '+retries' placers of the orders
    threads: int  # torch threads per model
    box_turns: int = 1  # inference's symmetry average (AffordancePredictor box_turns), both models
    settings: PlacementSettings = DEFAULT_SETTINGS  # the cell config's, as the affordance node gets them
    twin: bool = True  # also the placers that check candidates in the box's twin (developed+twin, ...)


def build(setup: EvalSetup, out: Path) -> tuple[Evaluation, dict[str, Placer], dict[str, Placer]]:
    """(evaluation, rates placers, orders placers): what cli.run builds, from a setup."""
    from pack_affordance.inference.predictor import AffordancePredictor
    from pack_sim.packing_sim import PackingSim

    sim = PackingSim(box=setup.box, catalogue=setup.catalogue or None)
    predictors = {
        name: AffordancePredictor(path, threads=setup.threads or None, box_turns=setup.box_turns)
        for name, path in (("developed", setup.developed), ("baseline", setup.baseline))
    }
    settings = setup.settings
    models: dict[str, ModelPlacer] = {name: ModelPlacer(name, p, settings) for name, p in predictors.items()}
    baselines: dict[str, Placer] = {
        "random_stable": RandomStablePlacer(yaws=settings.yaws),
        "oracle": OraclePlacer(yaws=settings.yaws),
    }
    twins: dict[str, Placer] = {}
    if setup.twin:  # the model ranks and the twin checks; uniform proposals with the same checks
        twins["developed+twin"] = VerifiedModelPlacer("developed+twin", predictors["developed"], settings)
        twins["developed+twin/network"] = VerifiedModelPlacer(
            "developed+twin/network", predictors["developed"], settings, verify=NETWORK_FIRST
        )
        twins["proposals+twin"] = ProposalTwinPlacer(settings=settings, verify=NETWORK_FIRST)
    order_placers: dict[str, Placer] = {}
    for name, predictor in predictors.items():
        order_placers[name] = models[name]
        order_placers[f"{name}+retries"] = ModelPlacer(f"{name}+retries", predictor, settings, setup.retries)
    order_placers |= twins
    order_placers["oracle"] = baselines["oracle"]
    ev = Evaluation(sim, dict(models), baselines, out, setup.quick, setup.seed)
    return ev, {**models, **twins, **baselines}, order_placers


_BUILT: tuple[EvalSetup, tuple] | None = None  # per Ray worker process


def _built(setup: EvalSetup) -> tuple[Evaluation, dict[str, Placer], dict[str, Placer]]:
    global _BUILT
    if _BUILT is None or _BUILT[0] != setup:
        _BUILT = (setup, build(setup, Path(os.environ.get("TMPDIR", "/tmp")) / "pack_eval_worker"))
    return _BUILT[1]


def rates_task(
    setup: EvalSetup, set_name: str, indices: list[int], names: list[str]
) -> list[dict[str, dict]]:
    """Body of one Ray task: some scenes of a rates set, the named placers on each."""
    from pack_cell.evaluation.rates import rate_scene

    ev, placers, _ = _built(setup)
    chosen = {n: placers[n] for n in names}
    return [rate_scene(ev, chosen, set_name, i) for i in indices]


def order_task(setup: EvalSetup, placer: str, order: list[str], index: int) -> dict:
    """Body of one Ray task: one whole order by one placer."""
    from pack_cell.evaluation.orders import order_run

    ev, _, order_placers = _built(setup)
    return order_run(ev, order_placers[placer], order, index)


class RayRunner:
    """``run_scenes`` and ``run_orders`` for rates.success_rates and orders.whole_orders, on Ray."""

    def __init__(self, setup: EvalSetup, address: str | None = None, workers: int | None = None) -> None:
        from pack_sim.datagen.ray_engine import init_ray

        self.setup = setup
        self.ray, self.owned = init_ray(address, workers)
        env = {k: os.environ.get(k, str(setup.threads or 1)) for k in THREAD_VARS}
        options = {"num_cpus": 1, "max_retries": 3, "runtime_env": {"env_vars": env}}
        self._rates = self.ray.remote(**options)(rates_task)
        self._order = self.ray.remote(**options)(order_task)

    def run_scenes(
        self, set_name: str, indices: list[int], names: Sequence[str]
    ) -> Iterator[dict[str, dict]]:
        """All tasks submitted at once; rows come back in order, as each task lands."""
        chunks = [indices[i : i + SCENES_PER_TASK] for i in range(0, len(indices), SCENES_PER_TASK)]
        refs = [self._rates.remote(self.setup, set_name, chunk, list(names)) for chunk in chunks]
        for ref in refs:
            yield from self.ray.get(ref)

    def run_orders(self, placer: str, todo: list[tuple[int, list[str]]]) -> Iterator[dict]:
        refs = [self._order.remote(self.setup, placer, list(o), j) for j, o in todo]
        for ref in refs:
            yield self.ray.get(ref)

    def close(self) -> None:
        if self.owned:
            self.ray.shutdown()


def setup_dict(setup: EvalSetup) -> dict:
    """The setup as it goes into results.json (checkpoints by file name: no machine's paths)."""
    d = asdict(setup)
    d["box"] = asdict(setup.box)
    d["developed"], d["baseline"] = Path(setup.developed).name, Path(setup.baseline).name
    return d
