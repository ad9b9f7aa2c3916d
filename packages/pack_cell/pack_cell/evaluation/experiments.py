"""The experiments of thesis chapter 3, reproduced in the simulator, plus success rates.

Each experiment takes an ``Evaluation`` (the simulator, the placers, the output folder, the
sizes) and returns a ``Section`` of the report: tables of computed numbers (the thesis's own
figures beside them where it has them, labelled as such), figure paths and plain-data results.
Everything is seeded: the same command gives the same numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pack_affordance.inference.heatmap_figure import save_heatmap_png
from pack_cell.evaluation import reference
from pack_cell.evaluation.experiment_figures import save_clusters_png, save_placement_png
from pack_cell.evaluation.placers import ModelPlacer, Placement, Placer, scene_items
from pack_cell.evaluation.statistics import (
    ClusterCentres,
    after_all_ms_md,
    cluster_centres,
    mean_sd,
)
from pack_cell.placement_loop import pack_order
from pack_msgs_py.sensing import ITEM_POINTS
from pack_sim.packing_sim import PackingSim
from pack_sim.plausibility import Distances, SceneItem, expected_rest, ms_md, special_case_applies


@dataclass
class Table:
    title: str
    header: list[str]
    rows: list[list]
    note: str = ""


@dataclass
class Section:
    name: str
    title: str
    intro: str
    tables: list[Table] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    results: dict = field(default_factory=dict)
    findings: list[str] = field(default_factory=list)


@dataclass
class Evaluation:
    sim: PackingSim
    models: dict[str, ModelPlacer]  # "developed", "baseline"
    baselines: dict[str, Placer]  # "random_stable", "oracle"
    out: Path
    quick: bool = False
    seed: int = 0
    record: Path | None = None  # --record: a 3D recording of every whole order that failed, here

    def figure(self, name: str) -> Path:
        (self.out / "figures").mkdir(parents=True, exist_ok=True)
        return self.out / "figures" / name

    def rel(self, path: Path) -> str:
        return str(path.relative_to(self.out))


def fmt(v: float | None, digits: int = 3) -> str:
    return "n.a." if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def pct(k: int, n: int) -> str:
    return "n.a." if n == 0 else f"{100 * k / n:.0f} % ({k}/{n})"


def place_in_scene(
    ev: Evaluation, placer: Placer, item: str, scene: Sequence[str] | None, seed: int
) -> Placement:
    """Build the scene (``None``: 1-5 items sampled from the seed) and let the placer place the item."""
    ev.sim.reset(seed=seed, items=None if scene is None else list(scene))
    return placer.place(ev.sim, item, seed)


def load_recording(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """The first cloud of a user recording: a RealSense .bag / .db3 file (read with the RealSense SDK
    where pyrealsense2 is installed, else in pure Python) or a ROS 2 bag folder."""
    from pack_msgs_py.names import REALSENSE_CLOUD_TOPIC
    from pack_perception.bags import read_cloud_bag
    from pack_perception.realsense_reader import read_recording

    if path.is_file():
        frame = next(iter(read_recording(path)), None)
        if frame is None:
            raise ValueError(f"{path} holds no depth frame")
        return frame.xyz, frame.rgb
    first = next(iter(read_cloud_bag(path, REALSENSE_CLOUD_TOPIC)), None)
    if first is None:
        raise ValueError(f"{path} holds no cloud on {REALSENSE_CLOUD_TOPIC}")
    return first.cloud.xyz, first.cloud.rgb


# --- 1 and 2: single items (known and novel) -------------------------------------------------------


def _case_summary(placements: list[Placement]) -> dict:
    ms = mean_sd([p.distances.ms for p in placements])
    md = mean_sd([p.distances.md for p in placements])
    defined = [p for p in placements if p.distances.ms_lt_md is not None]
    return {
        "first": {"ms": placements[0].distances.ms, "md": placements[0].distances.md},
        "ms_mean": ms[0],
        "ms_sd": ms[1],
        "md_mean": md[0],
        "md_sd": md[1],
        "ms_lt_md": sum(bool(p.distances.ms_lt_md) for p in defined),
        "defined": len(defined),
        "stable": sum(p.stable for p in placements),
        "plausible": sum(p.plausible for p in placements),
        "n": len(placements),
        "special_case": sum(p.distances.special_case for p in placements),  # placements on hard stackables
        "placements": [p.row() for p in placements],
    }


def single_items(ev: Evaluation, novel: bool) -> Section:
    cases = reference.NOVEL_CASES if novel else reference.SINGLE_CASES
    repeats = 2 if ev.quick else 10
    if ev.quick:
        cases = cases[:2]
    name = "novel" if novel else "single"
    section = Section(
        name,
        "Novel items (thesis 3.4)" if novel else "Single known items (thesis 3.3)",
        f"Each case: the acting item placed at the best point of each model in {repeats} scenes with "
        "the same items (scene seeds 0.., so the items lie differently each time); MS/MD of the "
        "predicted position (eq. 3.1-3.2; * = some placements of the soft acting item came to rest on "
        "a hard stackable item: thesis 3.3's special case counts those as its class there; on the "
        "floor the classes are strict, as the rule's). 'first' is the first scene, shown in the figure."
        + (" The acting items were never seen in training." if novel else ""),
    )
    for case in cases:
        by_model: dict[str, list[Placement]] = {m: [] for m in ev.models}
        for r in tqdm(range(repeats), desc=f"{name}: {case.item}", leave=False):
            for model, placer in ev.models.items():
                by_model[model].append(place_in_scene(ev, placer, case.item, case.scene, ev.seed + r))
        figure = ev.figure(f"{name}_{case.item}.png")
        save_placement_png(
            figure, [ps[0] for ps in by_model.values()], f"{case.item} in {', '.join(case.scene)}"
        )
        section.figures.append(ev.rel(figure))
        summaries = {m: _case_summary(ps) for m, ps in by_model.items()}
        section.results[case.item] = {"scene": list(case.scene), "models": summaries}
        star = " *" if any(s["special_case"] for s in summaries.values()) else ""
        rows = []
        for model, s in summaries.items():
            rows.append([model, "first", fmt(s["first"]["ms"]), fmt(s["first"]["md"]), "", ""])
            rows.append(
                [
                    model,
                    "mean",
                    fmt(s["ms_mean"]),
                    fmt(s["md_mean"]),
                    pct(s["ms_lt_md"], s["defined"]),
                    pct(s["stable"], s["n"]),
                ]
            )
            rows.append([model, "SD", fmt(s["ms_sd"]), fmt(s["md_sd"]), "", ""])
        for model, ref in case.thesis.items():
            for label, (ms, md) in ref.items():
                rows.append([f"thesis {model}", label, fmt(ms), fmt(md), "", ""])
        section.tables.append(
            Table(
                f"{case.item} ({'hard' if summaries['developed']['placements'][0]['hard'] else 'soft'}) in "
                f"{', '.join(case.scene)}{star}",
                ["model", "", "MS (m)", "MD (m)", "MS < MD", "stable"],
                rows,
                case.note,
            )
        )
        d, b = summaries["developed"], summaries["baseline"]
        if d["defined"] or b["defined"]:
            verdict = (
                f"MS < MD in {pct(d['ms_lt_md'], d['defined'])} of the developed model's placements and "
                f"{pct(b['ms_lt_md'], b['defined'])} of the baseline's"
            )
        else:
            verdict = "MD n.a. (the special case: resting on hard stackable items, which count as its class)"
        section.findings.append(
            f"{case.item}: {verdict}; mean MS {fmt(d['ms_mean'])} m (developed) vs {fmt(b['ms_mean'])} m "
            f"(baseline); plausible {pct(d['plausible'], d['n'])} vs {pct(b['plausible'], b['n'])}."
        )
    return section


# --- 3: real data through the camera path -------------------------------------------------------------


@dataclass
class RecordedScene:
    """A thesis 3.5 scene recorded as a noisy RealSense .bag and read back through the camera path."""

    bag: Path
    received_points: int
    recorded: tuple[np.ndarray, np.ndarray | None]  # the conditioned cloud from the recording
    clean: tuple[np.ndarray, np.ndarray | None]  # the simulator's noiseless cloud of the same scene
    scene: list[SceneItem]


def condition(ev: Evaluation, xyz: np.ndarray, rgb: np.ndarray | None):
    """A camera-frame cloud through camera_node's conditioning (the simulated camera's pose)."""
    from pack_perception.conditioning import (
        DEFAULT_CAMERA_POSITION,
        DEFAULT_CAMERA_RPY_DEG,
        ConditioningConfig,
        condition_cloud,
        pose_matrix,
    )

    box_from_camera = pose_matrix(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG)
    return condition_cloud(xyz, rgb, box_from_camera, ConditioningConfig(box=ev.sim.world.box, seed=ev.seed))


def record_scene(ev: Evaluation, k: int, case: reference.RealCase, rec_dir: Path) -> RecordedScene:
    """Build the case's scene, record it with sensor noise, read the recording back, condition it."""
    from pack_perception.realsense_bag import read_realsense_bag, write_realsense_bag
    from pack_perception.sim_recording import SensorNoise, pixel_index_intrinsics, sensor_images

    ev.sim.reset(seed=ev.seed + k, items=list(case.scene))
    obs = ev.sim.observe(seed=ev.seed + k)
    depth, colour = sensor_images(obs.frame, SensorNoise(), np.random.default_rng(ev.seed + k))
    intrinsics = pixel_index_intrinsics(ev.sim.camera.config.intrinsic_matrix())
    bag = rec_dir / f"scene_{k + 1}_{case.item}.bag"
    if bag.exists():
        bag.unlink()
    write_realsense_bag(bag, [(10**18, depth, colour)], intrinsics, intrinsics)
    frame = next(read_realsense_bag(bag))
    cloud = condition(ev, frame.xyz, frame.rgb)
    return RecordedScene(
        bag,
        frame.received_points,
        (cloud.xyz, cloud.rgb),
        (obs.cloud.xyz, obs.cloud.rgb),
        scene_items(ev.sim),
    )


def real_data(ev: Evaluation, recordings: Sequence[tuple[Path, str]] = ()) -> Section:
    section = Section(
        "real",
        "Recorded scenes through the camera path (thesis 3.5)",
        "No real camera is available here, so each scene of thesis 3.5 is recorded from the simulator as a "
        "librealsense .bag with sensor-like noise (depth noise growing with distance squared, flying and "
        "invalid pixels, colour noise; `recordings/`), read back, deprojected, and conditioned by the "
        "camera_node's code (box frame, crop, outlier removal, 10,000 points). MS/MD use the known item "
        "positions. 'clean' is the same scene's noiseless simulator cloud. User recordings given with "
        "--recording are scored the same way (MS/MD n.a.: their item positions are unknown).",
    )
    rec_dir = ev.out / "recordings"
    rec_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    cases = reference.REAL_CASES[:1] if ev.quick else reference.REAL_CASES
    for k, case in enumerate(tqdm(cases, desc="real", leave=False)):
        rec = record_scene(ev, k, case, rec_dir)
        item = ev.sim.item_cloud(case.item, ITEM_POINTS)
        spec = ev.sim.library.spec(case.item)
        hard = spec.hard
        result = {"item": case.item, "scene": list(case.scene), "bag": ev.rel(rec.bag), "models": {}}
        for model, placer in ev.models.items():
            for source, (xyz, rgb) in (("recording", rec.recorded), ("clean", rec.clean)):
                heatmap = placer.predictor.predict(
                    xyz, rgb, item.xyz, item.rgb, placer.settings.yaws, seed=ev.seed
                )
                best_xy = heatmap.best_xyz[:2]
                rest = expected_rest(spec.size, best_xy, heatmap.best_yaw, rec.scene, ev.sim.world.box)
                special = special_case_applies(hard, rest.supports, rec.scene)  # on a hard stackable top
                d = ms_md(best_xy, hard, rec.scene, special_case=special)
                result["models"].setdefault(model, {})[source] = {
                    "best": [round(float(v), 4) for v in heatmap.best_xyz],
                    "score": heatmap.best_score,
                    "ms": d.ms,
                    "md": d.md,
                    "ms_lt_md": d.ms_lt_md,
                }
                rows.append(
                    [
                        f"{k + 1}: {case.item}",
                        model,
                        source,
                        fmt(d.ms),
                        fmt(d.md),
                        _yes_no(d.ms_lt_md),
                        f"{heatmap.best_score:.2f}",
                    ]
                )
                if source == "recording":
                    fig = ev.figure(f"real_{k + 1}_{case.item}_{model}.png")
                    save_heatmap_png(fig, heatmap, rgb, f"recorded scene {k + 1}: {case.item} ({model})")
                    section.figures.append(ev.rel(fig))
        result["points"] = rec.received_points
        section.results[f"scene_{k + 1}"] = result
    for path, item_name in recordings:
        try:
            xyz, rgb = load_recording(path)
            cloud = condition(ev, xyz, rgb)
        except (OSError, ValueError) as exc:  # BagError, ConditioningError: the others still count
            tqdm.write(f"real: {path} skipped: {exc}")
            section.results.setdefault("unreadable", {})[str(path)] = str(exc)
            rows.append([f"{path.name}: {item_name}", "-", "unreadable", "n.a.", "n.a.", "n.a.", str(exc)])
            continue
        item = ev.sim.item_cloud(item_name, ITEM_POINTS)
        for model, placer in ev.models.items():
            heatmap = placer.predictor.predict(
                cloud.xyz, cloud.rgb, item.xyz, item.rgb, placer.settings.yaws, seed=ev.seed
            )
            fig = ev.figure(f"user_{path.stem}_{item_name}_{model}.png")
            save_heatmap_png(fig, heatmap, cloud.rgb, f"{path.name}: {item_name} ({model})")
            section.figures.append(ev.rel(fig))
            rows.append(
                [
                    f"{path.name}: {item_name}",
                    model,
                    "user recording",
                    "n.a.",
                    "n.a.",
                    "n.a.",
                    f"{heatmap.best_score:.2f}",
                ]
            )
    section.tables.append(
        Table(
            "Predicted positions",
            ["scene: item", "model", "cloud", "MS (m)", "MD (m)", "MS < MD", "best score"],
            rows,
            "Thesis 3.5 reports these scenes qualitatively (figures 3.6-3.8), without distances.",
        )
    )
    return section


# --- 4: packing lists --------------------------------------------------------------------------------


@dataclass
class ListRun:
    """One model packing one order from an empty box: the placements, then the box at the end."""

    placements: list[Placement]
    final: list[SceneItem]  # every item where it finally lies
    after: list[Distances]  # each final item's MS / MD against all the others
    centres: ClusterCentres


def pack_list(ev: Evaluation, placer: Placer, items: Sequence[str], desc: str) -> ListRun:
    """Pack the order item by item into an empty box at the placer's best point (no retries)."""
    ev.sim.reset(seed=ev.seed, items=[])
    with tqdm(total=len(items), desc=desc, leave=False) as bar:
        placements, _ = pack_order(
            items,
            lambda i, name: placer.place(ev.sim, name, ev.seed + i),
            on_item=lambda _i, _p: bar.update(),
        )
    final = scene_items(ev.sim)
    return ListRun(placements, final, after_all_ms_md(final), cluster_centres(final))


def _yes_no(value: bool | None) -> str:
    return "n.a." if value is None else ("yes" if value else "no")


def _list_results(order: reference.ListOrder, runs: dict[str, ListRun]) -> dict:
    return {
        "order": list(order.items),
        "models": {
            model: {
                "placements": [p.row() for p in run.placements],
                "after": [{"item": s.name, "ms": a.ms, "md": a.md} for s, a in zip(run.final, run.after)],
                "hard_centre": run.centres.hard,
                "soft_centre": run.centres.soft,
                "separation": run.centres.separation,
                "stable": sum(p.stable for p in run.placements),
                "plausible": sum(p.plausible for p in run.placements),
            }
            for model, run in runs.items()
        },
    }


def _list_tables(order: reference.ListOrder, runs: dict[str, ListRun]) -> list[Table]:
    during_rows, after_rows = [], []
    for model, run in runs.items():
        for p in run.placements:
            d = p.distances
            during_rows.append(
                [
                    model,
                    p.item,
                    fmt(d.ms),
                    fmt(d.md),
                    _yes_no(d.ms_lt_md),
                    _yes_no(p.stable),
                    _yes_no(p.plausible),
                ]
            )
        during = [p.distances for p in run.placements]
        m = (mean_sd([d.ms for d in during])[0], mean_sd([d.md for d in during])[0])
        during_rows.append([model, "**mean**", fmt(m[0]), fmt(m[1]), "", "", ""])
        after_rows += [[model, s.name, fmt(a.ms), fmt(a.md)] for s, a in zip(run.final, run.after)]
        am = (mean_sd([a.ms for a in run.after])[0], mean_sd([a.md for a in run.after])[0])
        after_rows.append([model, "**mean**", fmt(am[0]), fmt(am[1])])
        after_rows.append([model, "cluster centres apart (m)", fmt(run.centres.separation), ""])
    for model, rows in order.thesis_during.items():
        during_rows += [[f"thesis {model}", n, fmt(ms), fmt(md), "", "", ""] for n, ms, md in rows]
    for model, rows in order.thesis_after.items():
        after_rows += [[f"thesis {model}", n, fmt(ms), fmt(md)] for n, ms, md in rows]
    n = len(order.items)
    return [
        Table(
            f"{n} items, during placement: {', '.join(order.items)}",
            ["model", "item", "MS (m)", "MD (m)", "MS < MD", "stable", "plausible"],
            during_rows,
            order.note,
        ),
        Table(f"{n} items, after all are placed", ["model", "item", "MS (m)", "MD (m)"], after_rows),
    ]


def _list_finding(order: reference.ListOrder, runs: dict[str, ListRun]) -> str:
    n = len(order.items)
    summary = []
    for model, run in runs.items():
        am = (mean_sd([a.ms for a in run.after])[0], mean_sd([a.md for a in run.after])[0])
        stable = sum(p.stable for p in run.placements)
        plausible = sum(p.plausible for p in run.placements)
        summary.append(
            f"{model} mean MS {fmt(am[0])} / MD {fmt(am[1])} m after all, centres "
            f"{fmt(run.centres.separation)} m apart, {stable}/{n} stable, {plausible}/{n} plausible"
        )
    return f"{n}-item order: " + "; ".join(summary) + "."


def packing_lists(ev: Evaluation) -> Section:
    orders = reference.LIST_ORDERS[:1] if ev.quick else reference.LIST_ORDERS
    section = Section(
        "list",
        "Packing lists of items from an empty box (thesis 3.6)",
        "Each order is packed item by item into an empty box at each model's best point (no retries). "
        "'During' distances are measured when the item is placed (to the items already in the box); "
        "'after' distances once every item lies where it came to rest. Cluster centres: the mean position "
        "of the hard and of the soft items at the end.",
    )
    for order in orders:
        n = len(order.items)
        runs = {
            model: pack_list(ev, placer, order.items, f"list {n} {model}")
            for model, placer in ev.models.items()
        }
        section.results[f"{n}_items"] = _list_results(order, runs)
        section.tables += _list_tables(order, runs)
        figure = ev.figure(f"list_{n}_items.png")
        save_clusters_png(
            figure, {m: (r.final, r.centres) for m, r in runs.items()}, f"{n} items packed from an empty box"
        )
        section.figures.append(ev.rel(figure))
        section.findings.append(_list_finding(order, runs))
    return section
