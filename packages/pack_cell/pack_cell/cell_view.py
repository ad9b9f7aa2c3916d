"""cell_view: an order as a Rerun recording, the cell's 3D view without ROS (issue 36, item 3).

Rerun (rerun-sdk) ships the viewer with the logging library: ``rerun cell.rrd`` opens a recording
in its own window, ``rerun --web-viewer cell.rrd`` serves it to a browser on localhost where there
is no display, and a viewer started first (``pack_cell --view``) shows an order live as it packs.
This module is ROS-free: it takes plain arrays and the cell's payloads (``PackedItem``,
``PlacementCandidate``); the packer node feeds it per step, the evaluation per failed order.

One recording per order (recording id: the order id) on the timeline ``item`` (the item's index in
the order; ``wall_time`` beside it), per step:

- ``box``: the carton (static: its inner walls as a wireframe and its floor);
- ``scene/cloud``: the scene cloud after the step's drop (xyz and the camera's colours);
- ``heatmap``: the cloud the prediction was made on, coloured by affordance (viridis, 0..1, as the
  report's figures);
- ``candidates``: the prediction's candidates as arrows down onto their points, coloured by score,
  labelled with their rank; ``candidates/chosen``: the executed placement, highlighted;
- ``items/<index>_<name>``: each placed item as a box of its catalogue size where it came to rest
  (the packer's own result), in its colour, labelled with name and class; it stays for later steps;
- ``step``: the step as a short Markdown text; ``figure/step``: the report's PNG of the step, and
  ``figure/packed_box`` the report's packed box (at the last step);
- ``metrics/score``, ``metrics/seconds``: the executed candidate's score and the item's total time.

``rerun`` is imported only when a view is asked for: the packer without one does not pay for it.
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pack_msgs_py.box import BoxSpec
from pack_msgs_py.payloads import PackedItem, PlacementCandidate

APPLICATION_ID = "pack_cell"
VIEW_FILE = "cell.rrd"
"""The recording's name in the order's report folder."""
TIMELINE = "item"
"""The sequence timeline: the item's index in the order (0 = the first item)."""
WALL_TIMELINE = "wall_time"
STEP_ENTITIES = ("scene/cloud", "heatmap", "candidates", "candidates/chosen", "step")
"""What every step logs that had a prediction (a failed item logs ``step`` alone)."""
ARROW_LENGTH = 0.06  # m, candidate arrows end on their scene point
CHOSEN_RGB = (255, 0, 160)
SOFT_RGB, HARD_RGB = (80, 200, 120), (70, 130, 230)  # item labels' class colours (outline)


def viridis(scores: np.ndarray) -> np.ndarray:
    """Scores (0..1) as uint8 RGB with the report's colour map."""
    from matplotlib import colormaps

    rgba = colormaps["viridis"](np.clip(np.asarray(scores, dtype=float), 0.0, 1.0))
    return (rgba[:, :3] * 255).astype(np.uint8)


def _rgb(colors: Any) -> np.ndarray | None:
    if colors is None:
        return None
    arr = np.asarray(colors)
    if arr.dtype != np.uint8:
        arr = np.clip(arr * 255.0 if arr.size and float(arr.max()) <= 1.0 else arr, 0, 255).astype(np.uint8)
    return arr


def _item_colour(spec_colors: Sequence[Sequence[float]] | None) -> tuple[int, int, int]:
    if not spec_colors:
        return (200, 200, 200)
    c = [float(v) for v in spec_colors[0]]
    scale = 255.0 if max(c) <= 1.0 else 1.0
    return tuple(int(min(max(v * scale, 0), 255)) for v in c)  # type: ignore[return-value]


def blueprint() -> Any:
    """The layout a recording opens with: the packed box and the heatmap side by side, the step's
    figure and text below; panels collapsed, the time panel open (the item timeline)."""
    import rerun.blueprint as rrb

    eye = dict(position=(0.38, -0.52, 0.5), look_target=(0.0, 0.0, 0.04), eye_up=(0.0, 0.0, 1.0))
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(
                    name="packed box",
                    origin="/",
                    contents=["+ /box/**", "+ /scene/**", "+ /items/**", "+ /candidates/chosen"],
                    eye_controls=rrb.EyeControls3D(**eye),
                ),
                rrb.Spatial3DView(
                    name="heatmap and candidates",
                    origin="/",
                    contents=["+ /box/**", "+ /heatmap", "+ /candidates/**"],
                    eye_controls=rrb.EyeControls3D(**eye),
                ),
            ),
            rrb.Horizontal(
                rrb.Tabs(
                    rrb.Spatial2DView(name="step figure", origin="/figure/step"),
                    rrb.Spatial2DView(name="packed box figure", origin="/figure/packed_box"),
                ),
                rrb.TextDocumentView(name="step", origin="/step"),
                rrb.TimeSeriesView(name="score of the executed candidate", origin="/metrics/score"),
                column_shares=[3, 2, 2],
            ),
            row_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )


def free_path(folder: Path, name: str = VIEW_FILE) -> Path:
    """``folder/name``, or ``cell.2.rrd``... where a resumed order's earlier part holds that name
    (same recording id: the viewer opens the parts as one recording)."""
    path = folder / name
    k = 2
    while path.exists():
        path = folder / f"{Path(name).stem}.{k}{Path(name).suffix}"
        k += 1
    return path


class CellView:
    """Logs one order: to an .rrd file (``path``), to a running viewer (``url``, its gRPC
    address), or both. Every call is cheap next to a drop (the SDK encodes and writes in its own
    threads); ``close`` flushes and ends the recording."""

    def __init__(
        self,
        order_id: str,
        box: BoxSpec,
        *,
        path: str | Path | None = None,
        url: str = "",
        flush_timeout_s: float = 10.0,
    ) -> None:
        import rerun as rr

        if path is None and not url:
            raise ValueError("a CellView needs a file path, a viewer url or both")
        self.rr = rr
        self.order_id = order_id
        self.path = Path(path) if path is not None else None
        self.url = url
        self.flush_timeout_s = flush_timeout_s
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=order_id, send_properties=True)
        sinks: list[Any] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.path)))
        if url:
            sinks.append(rr.GrpcSink(url))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        self.rec.send_recording_name(f"order {order_id}")
        self._log_box(box)
        self.steps = 0

    def _log_box(self, box: BoxSpec) -> None:
        rr, rec = self.rr, self.rec
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        colour = tuple(int(255 * c) for c in box.color)
        rec.log(
            "box/walls",
            rr.Boxes3D(
                centers=[(0.0, 0.0, box.inner_z / 2)],
                half_sizes=[(box.half_x + box.wall / 2, box.half_y + box.wall / 2, box.inner_z / 2)],
                colors=[colour],
                radii=[0.002],
                labels=[f"box {box.inner_x:.2f} x {box.inner_y:.2f} x {box.inner_z:.2f} m"],
                show_labels=False,
            ),
            static=True,
        )
        rec.log(
            "box/floor",
            rr.Boxes3D(
                centers=[(0.0, 0.0, -box.floor / 2)],
                half_sizes=[(box.half_x + box.wall, box.half_y + box.wall, box.floor / 2)],
                colors=[(*colour, 255)],
                fill_mode="solid",
            ),
            static=True,
        )

    def _at(self, index: int, wall_time: float | None = None) -> None:
        self.rec.set_time(TIMELINE, sequence=int(index))
        self.rec.set_time(WALL_TIMELINE, timestamp=time.time() if wall_time is None else wall_time)

    def step(
        self,
        item: PackedItem,
        *,
        size: Sequence[float] | None = None,
        colors: Sequence[Sequence[float]] | None = None,
        scene: tuple[np.ndarray, np.ndarray | None] | None = None,
        heatmap: tuple[np.ndarray, np.ndarray] | None = None,
        candidates: Sequence[PlacementCandidate] = (),
        text: str = "",
        wall_time: float | None = None,
    ) -> None:
        """One item of the order at ``item.index``: ``scene`` (xyz, rgb) after the drop, the
        ``heatmap`` (xyz, scores) it was placed from, the prediction's ``candidates`` (best
        first), and the item as the packer reports it (placed where ``item.final_position`` says,
        ``size`` its catalogue x, y, z extents, ``colors`` its catalogue colours)."""
        rr, rec = self.rr, self.rec
        self._at(item.index, wall_time)
        if scene is not None:
            xyz, rgb = scene
            rec.log("scene/cloud", rr.Points3D(np.asarray(xyz, np.float32), colors=_rgb(rgb), radii=0.0025))
        if heatmap is not None:
            xyz, scores = heatmap
            rec.log("heatmap", rr.Points3D(np.asarray(xyz, np.float32), colors=viridis(scores), radii=0.003))
        if candidates:
            ends = np.array([(c.x, c.y, c.z) for c in candidates], np.float32)
            rec.log(
                "candidates",
                rr.Arrows3D(
                    origins=ends + np.array([0.0, 0.0, ARROW_LENGTH], np.float32),
                    vectors=np.tile(np.array([0.0, 0.0, -ARROW_LENGTH], np.float32), (len(ends), 1)),
                    colors=viridis([c.score for c in candidates]),
                    radii=0.003,
                    labels=[f"{k} ({c.score:.2f})" for k, c in enumerate(candidates, start=1)],
                    show_labels=False,
                ),
            )
        if item.placed:
            chosen = np.array([[item.x, item.y, item.z]], np.float32)
            source = f", {item.chosen_from}" if item.chosen_from else ""
            rec.log(
                "candidates/chosen",
                rr.Arrows3D(
                    origins=chosen + np.array([0.0, 0.0, 1.6 * ARROW_LENGTH], np.float32),
                    vectors=[(0.0, 0.0, -1.6 * ARROW_LENGTH)],
                    colors=[CHOSEN_RGB],
                    radii=0.006,
                    labels=[f"{item.item} ({item.score:.2f}{source})"],
                ),
            )
            if size is not None:
                self._log_item(item, size, colors)
        else:
            rec.log("candidates/chosen", rr.Clear(recursive=False))
        rec.log("step", rr.TextDocument(text or _step_text(item), media_type="text/markdown"))
        if item.placed:
            rec.log("metrics/score", rr.Scalars([item.score]))
        rec.log("metrics/seconds", rr.Scalars([item.total_s]))
        self.steps += 1

    def _log_item(
        self, item: PackedItem, size: Sequence[float], colors: Sequence[Sequence[float]] | None
    ) -> None:
        rr = self.rr
        sx, sy, sz = (float(v) for v in size[:3])
        fx, fy, fz = (float(v) for v in item.final_position)
        if not any((fx, fy, fz)):  # no rest position reported: where it was aimed
            fx, fy, fz = item.x, item.y, item.z
        self.rec.log(
            f"items/{item.index:02d}_{item.item}",
            rr.Boxes3D(
                centers=[(fx, fy, fz + sz / 2)],
                half_sizes=[(sx / 2, sy / 2, sz / 2)],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=float(item.yaw))],
                colors=[(*_item_colour(colors), 150)],  # see-through: the cloud shows inside
                fill_mode="solid",
                labels=[f"{item.index + 1} {item.item} ({'hard' if item.hard else 'soft'})"],
            ),
        )

    def figure(self, index: int, png: str | Path, entity: str = "figure/step") -> None:
        """The report's PNG of step ``index`` (drawn after the order: logged at its step;
        ``figure/packed_box``: the packed box, at the last step)."""
        self._at(index)
        self.rec.log(entity, self.rr.EncodedImage(path=Path(png)))

    def close(self) -> None:
        """Flush what is logged (to the file, and to the viewer within ``flush_timeout_s``)."""
        try:
            self.rec.flush(timeout_sec=self.flush_timeout_s)
        finally:
            self.rec.disconnect()


def _step_text(item: PackedItem) -> str:
    head = f"### {item.index + 1}. {item.item} ({'hard' if item.hard else 'soft'})"
    if not item.placed:
        return f"{head}\n\n**not placed**: {item.error}"
    ms = "n.a." if item.ms is None else f"{item.ms:.3f}"
    md = "n.a." if item.md is None else f"{item.md:.3f}"
    rows = [
        f"- at ({item.x:+.3f}, {item.y:+.3f}) m, yaw {math.degrees(item.yaw):.0f} deg, "
        f"score {item.score:.2f}",
        f"- attempts {item.attempts}, {'stable' if item.stable else 'UNSTABLE'}, "
        f"{'plausible' if item.plausible else 'not plausible'} ({item.clause or '-'})",
        f"- MS {ms}, MD {md}",
        f"- {item.total_s:.2f} s (predict {item.predict_s:.2f}, place {item.place_s:.2f})",
    ]
    if item.checked:
        rows.append(
            f"- twin: checked {item.checked}, executed rank {item.chosen_rank} from {item.chosen_from or '-'}"
            f", {'accepted' if item.twin_accepted else 'none accepted'} ({item.twin_clause or '-'})"
        )
    return head + "\n\n" + "\n".join(rows)


# --- reading a recording back (tests, a quick look from the terminal) ----------------------------


def recording_steps(path: str | Path) -> dict[str, list[int]]:
    """Per entity path of the recording, the ``item`` steps it holds (sorted; static entities map
    to []): what a viewer shows on the item timeline."""
    from rerun.chunk import RrdReader

    out: dict[str, set[int]] = {}
    for chunk in RrdReader(Path(path)).stream().collect().stream():
        steps = out.setdefault(chunk.entity_path.lstrip("/"), set())
        if TIMELINE in chunk.timeline_names:
            steps.update(int(v) for v in chunk.to_record_batch().column(TIMELINE).to_pylist())
    return {entity: sorted(s) for entity, s in out.items()}


# --- the viewer ---------------------------------------------------------------------------------


def rerun_executable() -> str:
    """The rerun viewer that rerun-sdk installed beside this Python (the venv's bin), else PATH's."""
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else (shutil.which("rerun") or "rerun")


def rerun_binary() -> str:
    """The viewer's own binary (rerun-sdk's rerun_cli): what the cell starts, so that stopping the
    process stops the viewer (the venv's ``rerun`` is a Python wrapper that runs it as a child)."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        binary = Path(spec.origin).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if binary.is_file():
            return str(binary)
    return rerun_executable()


def open_command(path: str | Path, display: bool | None = None) -> str:
    """The command that opens a recording: the viewer's window, or with no display the web viewer
    on localhost (it prints the address to open)."""
    display = has_display() if display is None else display
    return f"{rerun_executable()} {'' if display else '--web-viewer '}{path}"


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def viewer_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("RERUN_ANALYTICS", "0")  # a cell sends no usage data
    return env


class LiveViewer:
    """A viewer process the cell streams to (``pack_cell --view``): the native window where there
    is a display, else a web viewer served on localhost. ``grpc_url`` is what the packer's
    ``view_url`` takes; ``web_url`` the page to open in a browser (web viewer only)."""

    def __init__(self, web: bool | None = None, grpc_port: int = 0, web_port: int = 0) -> None:
        self.web = (not has_display()) if web is None else web
        self.grpc_port = grpc_port or free_port()
        self.web_port = (web_port or free_port()) if self.web else 0
        self.grpc_url = f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"
        argv = [rerun_binary(), "--port", str(self.grpc_port), "--hide-welcome-screen"]
        if self.web:
            argv += ["--serve-web", "--web-viewer-port", str(self.web_port)]
        self.argv = argv
        self.proc: subprocess.Popen | None = None

    @property
    def web_url(self) -> str:
        if not self.web:
            return ""
        relay = self.grpc_url.replace(":", "%3A").replace("/", "%2F").replace("+", "%2B")
        return f"http://127.0.0.1:{self.web_port}/?url={relay}"

    def start(self, log_path: Path | None = None) -> LiveViewer:
        out: Any = subprocess.DEVNULL
        if log_path is not None:
            log_path.parent.mkdir(parents=True, exist_ok=True)
            out = open(log_path, "w")  # noqa: SIM115 (the viewer writes to it while it runs)
        self.proc = subprocess.Popen(self.argv, env=viewer_env(), stdout=out, stderr=subprocess.STDOUT)
        return self

    def wait_ready(self, timeout_s: float = 30.0) -> bool:
        """True once the viewer accepts connections on its gRPC port (and its web port)."""
        deadline = time.monotonic() + timeout_s
        ports = [self.grpc_port] + ([self.web_port] if self.web else [])
        while time.monotonic() < deadline:
            if self.proc is not None and self.proc.poll() is not None:
                return False
            if all(_listening(p) for p in ports):
                return True
            time.sleep(0.2)
        return False

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0
