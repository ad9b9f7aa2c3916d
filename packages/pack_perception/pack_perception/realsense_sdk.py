"""RealSense recordings through the RealSense SDK itself (pyrealsense2): playback and recording.

Where pyrealsense2 is installed, recordings are read the way the RealSense Viewer reads them: a
playback device in non-real-time mode (every frame, none dropped, as fast as they are consumed),
its depth units, its intrinsics and distortion models, its extrinsics, and rs.pointcloud mapped to
the colour frame (depth deprojected in the depth optical frame, each point's colour looked up
through the depth-to-colour extrinsics). The SDK reads ROS 1 .bag (what 2.57 and older record)
and ROS 2 .db3 (what 2.58 and later record) alike.

``write_sdk_recording`` records frames through the SDK: an rs.software_device with a depth sensor
(Z16, the depth units option) and a colour sensor (RGB8), their intrinsics and extrinsics, and an
rs.recorder on it, so a recording is a genuine SDK recording without a camera. pyrealsense2 2.59
records .db3 only (2.58 and later refuse a .bag file name); 2.57 and older record ROS 1 .bag.

The playback's frames are handed over through a bounded Python queue from the SDK's callback
threads: a blocking put there waits without the GIL, and with real time off the playback waits too,
so nothing is dropped and memory stays bounded. (An rs.frame_queue handed to sensor.start would be
called with the GIL held and deadlock once full.)
"""

from __future__ import annotations

import atexit
import queue
import sqlite3
import threading
import weakref
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from pack_perception.bags import BagError
from pack_perception.realsense_bag import (
    DEFAULT_DEPTH_UNITS,
    DEVICE_NAME,
    DEVICE_SERIAL,
    Intrinsics,
    RealSenseFrame,
    pair_nearest,
    pixel_lookup,
    recording_format,
)

_QUEUE_FRAMES = 8  # frames waiting between the playback and the reader (each a few hundred kB)
_COLOR_CHANNELS = {"rgb8": (0, 1, 2), "bgr8": (2, 1, 0), "rgba8": (0, 1, 2), "bgra8": (2, 1, 0)}


def sdk_version() -> str | None:
    """pyrealsense2's version, or None where it is not installed."""
    from importlib import metadata

    try:
        import pyrealsense2  # noqa: F401 - importable, not only listed
    except ImportError:
        return None
    try:
        return metadata.version("pyrealsense2")
    except metadata.PackageNotFoundError:  # built from source, no distribution metadata
        return "(version unknown)"


def _sdk() -> ModuleType:
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise BagError(
            "the RealSense SDK (pyrealsense2) is not installed: install requirements.txt's pin, "
            "or read the recording with the pure-Python reader (reader python)"
        ) from None
    return rs


def _rs_intrinsics(rs: ModuleType, intr: Intrinsics) -> Any:
    out = rs.intrinsics()
    out.width, out.height, out.fx, out.fy, out.ppx, out.ppy = (
        intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy,
    )  # fmt: skip
    out.model = getattr(rs.distortion, intr.model.lower().replace(" ", "_"))
    out.coeffs = list(intr.coeffs)
    return out


def intrinsics_from_sdk(intr: Any) -> Intrinsics:
    """An rs.intrinsics as this package's Intrinsics (the model by its SDK name)."""
    model = str(intr.model).rsplit(".", 1)[-1]
    return Intrinsics(
        intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy, model, tuple(intr.coeffs)
    )


def extrinsics_matrix(ext: Any) -> np.ndarray:
    """An rs.extrinsics (rotation column-major) as a 4x4 matrix: p_to = R p_from + t."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(ext.rotation, np.float64).reshape(3, 3).T
    m[:3, 3] = ext.translation
    return m


# --- reading -------------------------------------------------------------------------------------

_PLAYING: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _stop_playbacks() -> None:
    """A playback still open at exit (a replay interrupted by Ctrl-C) is stopped while Python runs."""
    for playback in list(_PLAYING):
        playback.close()


class SdkPlayback:
    """A recording opened with the SDK: its depth and colour streams, played without real time."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        recording_format(self.path)  # a clear error for a missing, foreign or folder path
        rs = self.rs = _sdk()
        self.ctx = rs.context()
        try:
            self.device = self.ctx.load_device(str(self.path))
        except RuntimeError as exc:
            raise BagError(f"the RealSense SDK cannot open {self.path}: {exc}") from None
        self.playback = self.device.as_playback()
        self.playback.set_real_time(False)
        self._sensors: list | None = None  # None: not played yet; [] once closed
        self._stop = threading.Event()
        self.depth_profile = self.color_profile = None
        self.depth_sensor = self.color_sensor = None
        found = []
        for sensor in self.device.query_sensors():
            for p in sensor.get_stream_profiles():
                found.append(f"{p.stream_name()} {p.format()}")
                if (
                    p.stream_type() == rs.stream.depth
                    and p.format() == rs.format.z16
                    and not self.depth_profile
                ):
                    self.depth_profile, self.depth_sensor = p.as_video_stream_profile(), sensor
                fmt = str(p.format()).rsplit(".", 1)[-1]
                if p.stream_type() == rs.stream.color and fmt in _COLOR_CHANNELS and not self.color_profile:
                    self.color_profile, self.color_sensor = p.as_video_stream_profile(), sensor
        if self.depth_profile is None:
            raise BagError(f"{self.path} has no Z16 depth stream (streams: {found})")
        self.depth_units = float(self.depth_sensor.as_depth_sensor().get_depth_scale())
        self.depth_intrinsics = intrinsics_from_sdk(self.depth_profile.get_intrinsics())
        self.color_intrinsics = self.color_from_depth = None
        if self.color_profile is not None:
            self.color_intrinsics = intrinsics_from_sdk(self.color_profile.get_intrinsics())
            self.color_from_depth = extrinsics_matrix(
                self.depth_profile.get_extrinsics_to(self.color_profile)
            )
            self.color_format = str(self.color_profile.format()).rsplit(".", 1)[-1]

    def raw_frames(self) -> Iterator[tuple[str, int, Any]]:
        """("depth" / "color", timestamp ns, the kept rs.frame) for every frame, in playback order.
        A playback plays once; leaving this early (or exiting the process) stops it cleanly."""
        rs = self.rs
        if self._sensors is not None:
            raise BagError(f"{self.path}: this playback has already been played; open the recording again")
        handoff: queue.Queue = queue.Queue(_QUEUE_FRAMES)
        stop = self._stop

        def on_frame(frame: Any) -> None:  # an SDK thread; the put waits without the GIL
            frame.keep()
            while not stop.is_set():
                try:
                    handoff.put(frame, timeout=0.05)
                    return
                except queue.Full:
                    continue

        streams: dict[Any, list] = {}
        for sensor, profile in (
            (self.depth_sensor, self.depth_profile),
            (self.color_sensor, self.color_profile),
        ):
            if profile is not None:
                streams.setdefault(sensor, []).append(profile)
        self._sensors = list(streams)
        _PLAYING.add(self)
        # Paused while the sensors start, so the first sensor to start cannot get frames the others miss.
        self.playback.pause()
        for sensor in self._sensors:
            sensor.open(streams[sensor])
        for sensor in self._sensors:
            sensor.start(on_frame)
        self.playback.resume()
        expected, played = recorded_depth_frames(self.path), 0
        try:
            while not stop.is_set():
                try:
                    frame = handoff.get(timeout=0.05)
                except queue.Empty:
                    if self.playback.current_status() == rs.playback_status.stopped and handoff.empty():
                        if expected is not None and played < expected:
                            raise BagError(
                                f"{self.path}: the RealSense SDK played {played} of its {expected} depth"
                                f" frames and stopped: the recording is damaged after frame {played}"
                            ) from None
                        return
                    continue
                kind = "depth" if frame.get_profile().stream_type() == rs.stream.depth else "color"
                played += kind == "depth"
                yield kind, round(frame.get_timestamp() * 1e6), frame
        finally:
            self.close()
            while not handoff.empty():
                handoff.get_nowait()

    def close(self) -> None:
        """Stop the playback (idempotent): callbacks still running give up their frames, so stopping
        and closing the sensors cannot block; done at exit too, before the interpreter shuts down
        (the SDK's threads must not call back into a finalizing interpreter)."""
        sensors, self._sensors = self._sensors or [], []
        if not sensors:
            return
        self._stop.set()
        for sensor in sensors:
            sensor.stop()
        for sensor in sensors:
            sensor.close()
        _PLAYING.discard(self)

    def frames(self) -> Iterator[RealSenseFrame]:
        """Each depth frame as a cloud: rs.pointcloud's vertices, coloured through its texture map."""
        pc = self.rs.pointcloud()
        color_on = self.color_profile is not None
        if color_on:
            channels = list(_COLOR_CHANNELS[self.color_format])
        for depth, color in pair_nearest(self.raw_frames(), color_on):
            if color is not None:
                pc.map_to(color)
            points = pc.calculate(depth)
            xyz = np.asanyarray(points.get_vertices()).view(np.float32).reshape(-1, 3)
            keep = xyz[:, 2] > 0
            rgb = None
            if color is not None:
                img = np.asanyarray(color.get_data())
                h, w = img.shape[:2]
                uv = np.asanyarray(points.get_texture_coordinates()).view(np.float32).reshape(-1, 2)
                index, inside = pixel_lookup(uv.astype(np.float64) * (w, h), w, h)
                keep &= inside
                rgb = np.ascontiguousarray(img.reshape(h * w, -1)[index[keep]][:, channels])
            yield RealSenseFrame(
                np.array(xyz[keep]),
                rgb,
                round(depth.get_timestamp() * 1e6),
                int(self.depth_intrinsics.width * self.depth_intrinsics.height),
                int(depth.get_frame_number()),
            )


def recorded_depth_frames(path: str | Path) -> int | None:
    """How many depth images a .db3 recording holds (its SQLite index, read without the SDK), or
    None where that cannot be told (a .bag, an unreadable index): the SDK stops silently at a
    damaged frame, so the count is what says the playback ended early."""
    if Path(path).suffix != ".db3":
        return None
    try:
        con = sqlite3.connect(f"file:{Path(path).resolve()}?mode=ro", uri=True)
        try:
            row = con.execute(
                "SELECT count(*) FROM messages JOIN topics ON messages.topic_id = topics.id "
                "WHERE topics.name LIKE '%/Depth_%/image/data%'"
            ).fetchone()
        finally:
            con.close()
    except sqlite3.Error:
        return None
    return int(row[0])


def read_sdk_recording(path: str | Path) -> Iterator[RealSenseFrame]:
    """The recording's depth frames as coloured clouds, played by the RealSense SDK."""
    return SdkPlayback(path).frames()


# --- recording -----------------------------------------------------------------------------------


def write_sdk_recording(
    path: str | Path,
    frames: Sequence[tuple[int, np.ndarray, np.ndarray]],
    depth_intrinsics: Intrinsics,
    color_intrinsics: Intrinsics,
    depth_units: float = DEFAULT_DEPTH_UNITS,
    color_in_depth: np.ndarray | None = None,
    fps: int = 30,
    compressed: bool = True,
    device_name: str = DEVICE_NAME,
    serial_number: str = DEVICE_SERIAL,
) -> Path:
    """Record (timestamp_ns, Z16 depth (H, W), RGB8 colour (H, W, 3)) frames with the SDK's own
    recorder on a software device, a recording the RealSense Viewer and the SDK open: a .db3 with
    pyrealsense2 2.58 and later (they refuse a .bag name), a ROS 1 .bag with 2.57 and older (even
    under a .db3 name).
    ``color_in_depth``: the colour camera's pose in the depth camera frame (4x4, default identity)."""
    rs = _sdk()
    path = Path(path)
    if path.exists():
        raise BagError(f"{path} already exists; a recording is never overwritten")
    if not frames:
        raise BagError("a recording needs at least one frame")
    for _t, depth, color in frames:
        if depth.shape != (depth_intrinsics.height, depth_intrinsics.width) or depth.dtype != np.uint16:
            raise BagError(f"depth frames must be uint16 {depth_intrinsics.height}x{depth_intrinsics.width}")
        if color.shape != (color_intrinsics.height, color_intrinsics.width, 3) or color.dtype != np.uint8:
            raise BagError(
                f"colour frames must be uint8 {color_intrinsics.height}x{color_intrinsics.width}x3"
            )
    color_from_depth = np.linalg.inv(
        np.eye(4) if color_in_depth is None else np.asarray(color_in_depth, float)
    )
    path.parent.mkdir(parents=True, exist_ok=True)

    device = rs.software_device()
    device.register_info(rs.camera_info.name, device_name)
    device.register_info(rs.camera_info.serial_number, serial_number)
    depth_sensor, color_sensor = device.add_sensor("Stereo Module"), device.add_sensor("RGB Camera")

    def stream(kind: Any, uid: int, intr: Intrinsics, fmt: Any, bpp: int) -> Any:
        s = rs.video_stream()
        s.type, s.index, s.uid, s.width, s.height = kind, 0, uid, intr.width, intr.height
        s.fps, s.bpp, s.fmt, s.intrinsics = fps, bpp, fmt, _rs_intrinsics(rs, intr)
        return s

    depth_profile = depth_sensor.add_video_stream(
        stream(rs.stream.depth, 0, depth_intrinsics, rs.format.z16, 2)
    )
    color_profile = color_sensor.add_video_stream(
        stream(rs.stream.color, 1, color_intrinsics, rs.format.rgb8, 3)
    )
    depth_sensor.add_read_only_option(rs.option.depth_units, float(depth_units))
    ext = rs.extrinsics()
    ext.rotation = color_from_depth[:3, :3].T.reshape(-1).tolist()  # column-major
    ext.translation = color_from_depth[:3, 3].tolist()
    depth_profile.register_extrinsics_to(color_profile, ext)

    try:
        recorder = rs.recorder(str(path), device, compressed)
    except RuntimeError as exc:  # e.g. 2.59 on a .bag name: "Output file must have .db3 extension"
        raise BagError(f"the RealSense SDK {sdk_version()} cannot record {path.name}: {exc}") from None
    sink = rs.frame_queue(1)  # the recorder writes each frame as it is pushed; the queue only drops
    sensors = ((depth_sensor, depth_profile), (color_sensor, color_profile))
    for sensor, profile in sensors:
        sensor.open(profile)
        sensor.start(sink)
    try:
        for number, (stamp_ns, depth, color) in enumerate(frames):
            for sensor, profile, pixels, bpp in (
                (depth_sensor, depth_profile, np.ascontiguousarray(depth), 2),
                (color_sensor, color_profile, np.ascontiguousarray(color), 3),
            ):
                f = rs.software_video_frame()
                f.pixels, f.bpp, f.stride = pixels, bpp, bpp * pixels.shape[1]
                f.timestamp, f.domain, f.frame_number = (
                    stamp_ns / 1e6,
                    rs.timestamp_domain.system_time,
                    number,
                )
                f.profile = profile.as_video_stream_profile()
                sensor.on_video_frame(f)
    finally:
        for sensor, _profile in sensors:
            sensor.stop()
        for sensor, _profile in sensors:
            sensor.close()
        del recorder  # the recorder writes the file out when it goes
    if not path.is_file():
        raise BagError(f"the RealSense SDK wrote no recording at {path}")
    return path
