"""Thesis algorithm 1 and the one order loop, written once.

``pack_order`` walks an order's items; what differs between its callers comes in as hooks: how one
item is placed, what ends the order early (a full box, a restarted simulator), what happens after
each item (journal, report, publish). The packer node, the evaluation's whole orders and packing
lists, data generation's model-packed order prefixes and ``pack_cell_order`` (the in-process cell)
all call it; nothing else iterates over an order's items.

``place_item`` is algorithm 1 for one item: sense, predict, place at the best point, retry the
next, judge.

The loop talks to a cell through ``CellClient``, a small interface with two implementations: the
in-process ``SimCell`` (a PackingSim and an AffordancePredictor: the evaluation, tests, scripts)
and the packer node (the same four calls over the cell's ROS topics). So the packer node, the
evaluation's model placer and the tests run the same placement code and judge it the same way.

For each item: note the box contents, get the ranked candidates for the item, drop it at the best
one (clipped into the inner walls), and if the drop was unstable take it out again and try the
next candidate, keeping the last attempt where it comes to rest; then judge the placement. The
box is a hard limit: a drop that comes to rest outside it (over a wall, on the ground, above the
rim) is never kept, and when no candidate stays inside, the box is full and the order ends there.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, TypeVar

import numpy as np

from pack_affordance.inference.heatmap import Heatmap
from pack_cell.judgement import Judgement, judge_placement
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.payloads import PackedItem, PlacementCandidate, PlacementCommand, PlacementResult
from pack_sim.assets.catalogue import ItemSpec
from pack_sim.plausibility import SceneItem

RETRIES = 2
"""Further candidates the cell tries after an unstable drop (0 = keep the first: algorithm 1 as the
thesis states it): the packer node's ``retries`` and the cell config's launch argument default."""

R = TypeVar("R")  # what one caller records of a packed item


class PlacementFailed(RuntimeError):
    """The cell could not place the item (no prediction, a timeout, a simulator error): says why."""


BOX_FULL = "box full"
"""How a BoxFull's message (and so a failed PackedItem's error) begins."""


class BoxFull(PlacementFailed):
    """No candidate left the item at rest inside the box: the order cannot go on. ``result`` and
    ``aimed`` are the last attempt's (the item was taken out again)."""

    def __init__(
        self, message: str, result: PlacementResult | None = None, aimed: PlacementCandidate | None = None
    ):
        super().__init__(message)
        self.result, self.aimed = result, aimed


@dataclass(frozen=True)
class Prediction:
    """What the model proposes for one item in the current box: ranked, distinct candidates."""

    candidates: tuple[PlacementCandidate, ...]  # best first
    predict_s: float  # the network
    present_s: float = 0.0  # presenting the item and sensing the scene, before the network
    checkpoint: str = ""
    heatmap: Heatmap | None = field(default=None, repr=False)  # for figures, where the client has it
    scene_rgb: np.ndarray | None = field(default=None, repr=False)
    scene_xyz: np.ndarray | None = field(default=None, repr=False)  # the cloud it was made on (the twin's)


@dataclass(frozen=True)
class Verification:
    """What the twin said before the drop (pack_cell.verification): plain data for reports."""

    chosen: PlacementCandidate  # the candidate to execute
    checked: int  # candidates checked, best first
    chosen_rank: int  # 1 = the network's best: the rank of the one executed among those checked
    accepted: bool  # the twin accepted the executed one (else none was: the best was taken)
    clause: str  # the twin's deciding clause for it
    reason: str
    verdicts: tuple[tuple[float, float, float, bool, str], ...]  # x, y, yaw, accepted, clause: each checked
    build_s: float  # building the twin
    seconds: float  # building and checking
    rule_checked: int = 0  # of checked, the twin's own rule places
    source: str = "network"  # where the executed candidate came from: "network" or "rule"


class Verifier(Protocol):
    """Checks a prediction's candidates before the drop; follows the box through the releases."""

    def choose(self, name: str, prediction: Prediction) -> Verification: ...

    def released(self, name: str, x: float, y: float, yaw: float) -> None: ...


class CellClient(Protocol):
    """The four things algorithm 1 asks of a cell."""

    box: BoxSpec

    def item_spec(self, name: str) -> ItemSpec: ...

    def scene_items(self) -> list[SceneItem]:
        """The items in the box now (ground truth of the simulator)."""
        ...

    def predict(self, name: str, request_id: str, seed: int) -> Prediction:
        """Present the item, sense the box and score it; raises PlacementFailed."""
        ...

    def place(self, command: PlacementCommand) -> PlacementResult:
        """Drop the item; raises PlacementFailed when no result comes."""
        ...


@dataclass
class PackStep:
    """One item placed by the loop: where it was aimed, what the drop did, how it is judged."""

    index: int
    spec: ItemSpec
    aimed: PlacementCandidate  # the candidate of the final attempt, x/y clipped into the box
    attempts: int
    result: PlacementResult
    judgement: Judgement
    scene_before: list[SceneItem]
    prediction: Prediction
    seconds: dict[str, float]  # present, predict, place, sense, total
    verification: Verification | None = None

    @property
    def stable(self) -> bool:
        return bool(self.result.stable)

    @property
    def success(self) -> bool:
        """Stable and plausible by the rule: what a packer wants of every placement."""
        return self.stable and self.judgement.plausible

    def packed_item(self, order_id: str) -> PackedItem:
        """This step as the cell's PackedItem payload (what the packer publishes and reports)."""
        a, d, s, v = self.aimed, self.judgement.distances, self.seconds, self.verification
        return PackedItem(
            order_id=order_id,
            index=self.index,
            item=self.spec.name,
            hard=self.spec.hard,
            placed=True,
            x=a.x,
            y=a.y,
            z=a.z,
            yaw=a.yaw,
            score=a.score,
            attempts=self.attempts,
            stable=self.stable,
            ms=d.ms,
            md=d.md,
            ms_lt_md=d.ms_lt_md,
            plausible=self.judgement.plausible,
            clause=self.judgement.clause,
            final_position=self.result.final_position,
            present_s=s["present"],
            predict_s=s["predict"],
            place_s=s["place"],
            sense_s=s["sense"],
            total_s=s["total"],
            checked=v.checked if v else 0,
            chosen_rank=v.chosen_rank if v else 0,
            rule_checked=v.rule_checked if v else 0,
            chosen_from=v.source if v else "",
            twin_accepted=v.accepted if v else None,
            twin_clause=v.clause if v else "",
            verify_s=v.seconds if v else 0.0,
            twin_build_s=v.build_s if v else 0.0,
        )


def failed_item(order_id: str, index: int, spec: ItemSpec, error: str, total_s: float) -> PackedItem:
    """An item the cell could not place, as a PackedItem with the reason."""
    return PackedItem(
        order_id=order_id,
        index=index,
        item=spec.name,
        hard=spec.hard,
        placed=False,
        x=0.0,
        y=0.0,
        z=0.0,
        yaw=0.0,
        score=0.0,
        attempts=0,
        stable=False,
        ms=None,
        md=None,
        ms_lt_md=None,
        plausible=False,
        clause="",
        final_position=(0.0, 0.0, 0.0),
        present_s=0.0,
        predict_s=0.0,
        place_s=0.0,
        sense_s=0.0,
        total_s=total_s,
        error=error,
    )


def place_item(
    client: CellClient,
    index: int,
    name: str,
    *,
    retries: int = 0,
    request_id: str = "",
    seed: int = 0,
    on_unstable: Callable[[str], None] | None = None,
    verifier: Verifier | None = None,
) -> PackStep:
    """Algorithm 1 for one item: up to ``retries`` further candidates after an unstable drop.
    With a ``verifier``, the candidate it chooses is tried first, then the others best first."""
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    spec = client.item_spec(name)
    t0 = time.perf_counter()
    scene_before = client.scene_items()
    prediction = client.predict(name, request_id or f"{index}", seed)
    if not prediction.candidates:
        raise PlacementFailed(f"the prediction for {name} has no candidates")
    verification = verifier.choose(name, prediction) if verifier is not None else None
    ranked = list(prediction.candidates)
    if verification is not None:  # the twin's choice first, then the network's others best first
        ranked = [verification.chosen, *(c for c in ranked if c != verification.chosen)]
    candidates = ranked[: retries + 1]
    place_s = sense_s = 0.0
    for attempt, c in enumerate(candidates, start=1):
        x, y = client.box.clip_xy(c.x, c.y)
        last = attempt == len(candidates)
        command = PlacementCommand(
            item=name, x=x, y=y, yaw=c.yaw, request_id=f"{request_id}/{attempt}", keep_if_unstable=last
        )
        result = client.place(command)
        place_s, sense_s = place_s + result.physics_s, sense_s + result.render_s
        if result.error:
            raise PlacementFailed(result.error)
        if result.stable and not result.outside:
            break
        if on_unstable is not None:
            why = f"outside the box ({result.outside})" if result.outside else "unstable"
            note = "taken out" if result.outside or not last else "left where it came to rest"
            on_unstable(
                f"{name}: {why} at candidate {attempt}/{len(candidates)} ({x:+.3f}, {y:+.3f}); {note}"
            )
    if result.outside:
        raise BoxFull(
            f"{BOX_FULL}: none of {len(candidates)} candidate(s) left {name} in the box "
            f"(last: {result.outside})",
            result,
            PlacementCandidate(x=x, y=y, z=c.z, yaw=c.yaw, score=c.score),
        )
    aimed = PlacementCandidate(x=x, y=y, z=c.z, yaw=c.yaw, score=c.score)
    if verifier is not None and result.kept:
        verifier.released(name, x, y, c.yaw)
    judgement = judge_placement(spec, (x, y), result.to_dict(), scene_before, client.box)
    seconds = {
        "present": prediction.present_s,
        "predict": prediction.predict_s,
        "place": place_s,
        "sense": sense_s,
        "total": time.perf_counter() - t0,
    }
    return PackStep(
        index, spec, aimed, attempt, result, judgement, scene_before, prediction, seconds, verification
    )


def pack_order(
    items: Sequence[str],
    place: Callable[[int, str], R],
    *,
    start: int = 0,
    stop_before: Callable[[], str] | None = None,
    stop_after: Callable[[R], str] | None = None,
    not_packed: Callable[[int, str, str], R] | None = None,
    on_item: Callable[[int, R], None] | None = None,
) -> tuple[list[R], str]:
    """The one loop over an order's items, from index ``start`` (a resumed order) to the end: the
    records of the items walked, and why the order stopped early ("" if it did not).

    ``place(index, name)`` packs one item and returns what the caller records of it.
    ``stop_before()`` (before each item) and ``stop_after(record)`` (after it) say why the rest of
    the order cannot be packed ("" = go on); once one has, each later item is recorded by
    ``not_packed(index, name, why)``. ``on_item(index, record)`` runs after every item, packed or
    not (journal, report, publish, a progress bar).
    """
    if (stop_before or stop_after) and not_packed is None:
        raise ValueError("an order that can stop needs not_packed to record the items it leaves out")
    out: list[R] = []
    stop = ""
    for index in range(start, len(items)):
        name = items[index]
        stop = stop or (stop_before() if stop_before else "")
        if stop:
            assert not_packed is not None
            record = not_packed(index, name, stop)
        else:
            record = place(index, name)
            stop = stop_after(record) if stop_after else ""
        out.append(record)
        if on_item is not None:
            on_item(index, record)
    return out, stop


def cell_step(
    client: CellClient,
    order_id: str,
    index: int,
    name: str,
    *,
    retries: int = RETRIES,
    seed: int = 0,
    verifier: Verifier | None = None,
) -> tuple[PackedItem, PackStep | None]:
    """One item of an order through algorithm 1: its PackedItem (with the reason if it failed) and
    its PackStep (None if it failed)."""
    t0 = time.perf_counter()
    try:
        step = place_item(
            client,
            index,
            name,
            retries=retries,
            request_id=f"{order_id}/{index}",
            seed=seed,
            verifier=verifier,
        )
    except PlacementFailed as exc:
        return failed_item(order_id, index, client.item_spec(name), str(exc), time.perf_counter() - t0), None
    return step.packed_item(order_id), step


def box_full(item: PackedItem) -> str:
    """The stop of an order whose box is full (no candidate left the item inside it), else ""."""
    return "the box is full" if not item.placed and item.error.startswith(BOX_FULL) else ""


def pack_cell_order(
    client: CellClient,
    items: Sequence[str],
    *,
    order_id: str = "order",
    retries: int = RETRIES,
    seed: int = 0,
    on_item: Callable[[PackedItem, PackStep | None], None] | None = None,
    verifier: Verifier | None = None,
) -> list[tuple[PackedItem, PackStep | None]]:
    """Place the items one after another into the client's current box (reset it first).

    An item that cannot be placed is reported (PackedItem with ``error``) and the order goes on,
    unless the box is full: then that item and every later one are reported as not packed.
    Unknown items fail before anything is placed.
    """
    specs = {name: client.item_spec(name) for name in items}
    records, _ = pack_order(
        items,
        lambda i, name: cell_step(
            client, order_id, i, name, retries=retries, seed=seed + i, verifier=verifier
        ),
        stop_after=lambda record: box_full(record[0]),
        not_packed=lambda i, name, why: (
            failed_item(order_id, i, specs[name], f"not packed: {why}", 0.0),
            None,
        ),
        on_item=(lambda _i, record: on_item(*record)) if on_item else None,
    )
    return records
