"""The RealSense D455 depth source (pyrealsense2): a live camera, or a recording (.db3 / .bag) played back.

:meth:`RealSenseSource.read` blocks until the next depth frame and returns it as a :class:`DepthFrame` on the
stack's clock (``None`` at the end of a recording). The asyncio shell runs it in a thread. What it does:

- streams z16 depth (848 × 480 at 30 fps by default, the D455's recommended mode) and takes the intrinsics and the
  depth scale from the device (or the recording);
- runs the librealsense post-processing chain in its documented order (decimation → threshold → depth-to-disparity
  → spatial → temporal → disparity-to-depth → hole filling), each filter switchable in :class:`RealSenseConfig`;
- maps device timestamps to the injected clock (:class:`ClockMapper`); recordings keep their recorded stamps;
- counts dropped frames from gaps in the device frame counter;
- on ``wait_for_frames`` timeouts ("Frame didn't arrive within …", the D4xx's best-known failure) makes a bounded
  number of reconnects, each with ``hardware_reset``, then fails with an error that says what to check.

Playback (perception/rs_playback.py) opens the recording as a playback device, switches it to non-real-time *before*
it starts (so no frame is skipped, whatever the consumer's speed) and reads the depth sensor through a callback.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from perception.types import CameraIntrinsics, DepthFrame


class CameraNotFoundError(RuntimeError):
    """No usable RealSense camera: the message says what to check."""


class CameraTimeoutError(RuntimeError):
    """The camera stopped delivering frames and reconnecting did not help."""


class RecordingError(RuntimeError):
    """A recording cannot be opened or is corrupt; the message names the file and the frame index."""


@dataclass(frozen=True)
class RealSenseConfig:
    width_px: int = field(default=848, metadata={"min": 256, "max": 1280})
    height_px: int = field(default=480, metadata={"min": 144, "max": 720})
    fps: int = field(default=30, metadata={"choices": (5, 15, 30, 60, 90)})
    serial: str = ""
    """Serial number of the camera to open; empty = the first one found."""
    wait_timeout_ms: int = field(default=1000, metadata={"min": 50, "max": 10000})
    """A frame not arriving within this is a timeout (librealsense's default is 5000; at 30 fps 1 s is plenty)."""
    max_reconnects: int = field(default=3, metadata={"min": 0, "max": 20})
    """Reconnect attempts (each with hardware_reset) per read before giving up."""
    reset_wait_s: float = field(default=3.0, metadata={"min": 0.0, "max": 30.0})
    """Pause after hardware_reset while the camera re-enumerates on USB."""
    decimation: bool = False
    """Off: the point cloud's pixel stride does the thinning, at no cost. On, it median-decimates in firmware-like
    fashion (quieter points) and the frame shrinks: set the point cloud's stride_px to 1."""
    decimation_magnitude: int = field(default=2, metadata={"min": 2, "max": 8})
    threshold: bool = True
    """Drops returns outside [threshold_min_m, threshold_max_m]: stereo error grows as z², far values are junk."""
    threshold_min_m: float = field(default=0.3, metadata={"min": 0.0, "max": 16.0})
    threshold_max_m: float = field(default=10.0, metadata={"min": 0.1, "max": 65.0})
    spatial: bool = False
    """Edge-preserving smoothing. Off by default: ~7 ms per 848 × 480 frame on one core, and the log-odds map
    already averages noise over frames."""
    spatial_magnitude: int = field(default=2, metadata={"min": 1, "max": 5})
    spatial_alpha: float = field(default=0.5, metadata={"min": 0.25, "max": 1.0})
    spatial_delta: int = field(default=20, metadata={"min": 1, "max": 50})
    temporal: bool = False
    """Blends each pixel with its history. Off by default: on a moving drone that history is another viewpoint,
    so obstacle edges smear and trail behind where they are; it suits a static camera only."""
    temporal_alpha: float = field(default=0.4, metadata={"min": 0.0, "max": 1.0})
    temporal_delta: int = field(default=20, metadata={"min": 1, "max": 100})
    hole_filling: bool = False
    """Off by default: it invents depth from neighbours, and an invented far value would clear unseen space."""
    hole_filling_mode: int = field(default=1, metadata={"choices": (0, 1, 2)})
    """0 fill from left, 1 farthest from around, 2 nearest from around."""


def make_filters(cfg: RealSenseConfig) -> list[Any]:
    """The enabled librealsense filters, in the order librealsense documents."""
    import pyrealsense2 as rs

    chain: list[Any] = []
    if cfg.decimation:
        chain.append(rs.decimation_filter(float(cfg.decimation_magnitude)))
    if cfg.threshold:
        chain.append(rs.threshold_filter(cfg.threshold_min_m, cfg.threshold_max_m))
    if cfg.spatial or cfg.temporal:
        chain.append(rs.disparity_transform(True))  # spatial and temporal work best in disparity
    if cfg.spatial:
        f = rs.spatial_filter()
        f.set_option(rs.option.filter_magnitude, cfg.spatial_magnitude)
        f.set_option(rs.option.filter_smooth_alpha, cfg.spatial_alpha)
        f.set_option(rs.option.filter_smooth_delta, cfg.spatial_delta)
        chain.append(f)
    if cfg.temporal:
        f = rs.temporal_filter()
        f.set_option(rs.option.filter_smooth_alpha, cfg.temporal_alpha)
        f.set_option(rs.option.filter_smooth_delta, cfg.temporal_delta)
        chain.append(f)
    if cfg.spatial or cfg.temporal:
        chain.append(rs.disparity_transform(False))
    if cfg.hole_filling:
        chain.append(rs.hole_filling_filter(cfg.hole_filling_mode))
    return chain


class ClockMapper:
    """Device timestamps → the stack's clock.

    Each frame arrives some latency after its device stamp, so (arrival − device) over-estimates the clock offset
    by that latency; the smallest value over the last ``window`` frames is the best estimate (the least-delayed
    frame), and a sliding window follows slow drift. A device clock that jumps back (a reset) restarts it."""

    def __init__(self, window: int = 300):
        self._offsets: deque[float] = deque(maxlen=window)
        self._last_device_s: float | None = None

    def reset(self) -> None:
        self._offsets.clear()
        self._last_device_s = None

    def map(self, device_s: float, arrival_s: float) -> float:
        if self._last_device_s is not None and device_s < self._last_device_s:
            self._offsets.clear()
        self._last_device_s = device_s
        self._offsets.append(arrival_s - device_s)
        return device_s + min(self._offsets)


@dataclass(frozen=True, eq=False)
class RawDepth:
    """A depth frame as a backend hands it over, after the filters."""

    depth: np.ndarray
    frame_number: int
    timestamp_ms: float
    intrinsics: CameraIntrinsics
    depth_scale_m: float
    arrival_s: float = 0.0
    """When it reached the host, on the stack's clock, read before the filters run (their time is not latency)."""


class Backend(Protocol):
    """Where frames come from: the live camera, a recording, or a test fake."""

    name: str
    live: bool

    def start(self) -> None: ...

    def wait(self, timeout_ms: int, clock: Callable[[], float]) -> RawDepth | None:
        """The next frame (``clock()`` read on arrival); None at the end of a recording; TimeoutError if none came
        in time."""

    def reset(self) -> None:
        """Recover a stalled device (hardware reset and restart)."""

    def stop(self) -> None: ...


class RealSenseSource:
    """Depth frames from a D455 (``path`` None) or a recording, on the clock ``clock()`` (seconds)."""

    def __init__(self, cfg: RealSenseConfig | None = None, clock: Callable[[], float] = time.monotonic,
                 path: str | Path | None = None, backend: Backend | None = None):
        self.cfg = cfg or RealSenseConfig()
        self.clock = clock
        if backend is None:
            if path is not None:
                from perception.rs_playback import PlaybackBackend  # its own module: imports this one

                backend = PlaybackBackend(Path(path), self.cfg)
            else:
                backend = _LiveBackend(self.cfg)
        self.backend = backend
        self.mapper = ClockMapper()
        self.frames = 0
        self.dropped_frames = 0
        self.timeouts = 0
        self.reconnects = 0
        self.intrinsics: CameraIntrinsics | None = None
        self._last_number: int | None = None
        self._started = False
        self._closed = False

    def __enter__(self) -> RealSenseSource:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        if self._closed:
            raise RuntimeError("this RealSense source is closed; make a new one")
        if not self._started:
            self.backend.start()
            self._started = True

    def close(self) -> None:
        """Stop streaming. Idempotent."""
        if self._started and not self._closed:
            self.backend.stop()
        self._closed = True

    def read(self) -> DepthFrame | None:
        """The next depth frame (blocking), or None at the end of a recording."""
        self.start()
        for attempt in range(self.cfg.max_reconnects + 1):
            try:
                raw = self.backend.wait(self.cfg.wait_timeout_ms, self.clock)
            except TimeoutError:
                self.timeouts += 1
                if not self.backend.live or attempt == self.cfg.max_reconnects:
                    break
                self.backend.reset()
                self.reconnects += 1
                self._last_number = None  # the frame counter restarts with the device
                self.mapper.reset()
                continue
            return None if raw is None else self._frame(raw)
        if not self.backend.live:
            raise RecordingError(f"{self.backend.name}: no frame after frame {self.frames - 1} "
                                 f"(waited {self.cfg.wait_timeout_ms} ms): the recording is corrupt or truncated")
        raise CameraTimeoutError(
            f"{self.backend.name}: no depth frame within {self.cfg.wait_timeout_ms} ms, and "
            f"{self.cfg.max_reconnects} reconnects with hardware_reset did not help. Check the USB 3 cable and "
            "port (a USB 2 link cannot carry 848x480 depth at 30 fps), the camera's power, and that "
            "`rs-enumerate-devices` lists it.")

    def _frame(self, raw: RawDepth) -> DepthFrame:
        if self._last_number is not None and raw.frame_number > self._last_number + 1:
            self.dropped_frames += raw.frame_number - self._last_number - 1
        self._last_number = raw.frame_number
        device_s = raw.timestamp_ms / 1000.0
        stamp = self.mapper.map(device_s, raw.arrival_s) if self.backend.live else device_s
        self.intrinsics = raw.intrinsics
        self.frames += 1
        return DepthFrame(stamp, raw.depth, raw.depth_scale_m, raw.intrinsics, raw.frame_number,
                          self.backend.name)


# -- backends -------------------------------------------------------------------------------------------------
def _raw_depth(frame: Any, filters: list[Any], depth_scale_m: float, arrival_s: float = 0.0) -> RawDepth:
    """Filter an rs.frame and copy it out (the frame's memory goes back to librealsense's pool)."""
    number = int(frame.get_frame_number())
    stamp_ms = float(frame.get_timestamp())
    for f in filters:
        frame = f.process(frame)
    vp = frame.profile.as_video_stream_profile()
    i = vp.get_intrinsics()
    intr = CameraIntrinsics(int(i.width), int(i.height), float(i.fx), float(i.fy), float(i.ppx), float(i.ppy))
    depth = np.asanyarray(frame.get_data()).copy()
    if depth.dtype != np.uint16 or depth.shape != (intr.height, intr.width):
        raise ValueError(f"expected a z16 depth frame of shape {(intr.height, intr.width)}, "
                         f"got {depth.dtype} {depth.shape}")
    return RawDepth(depth, number, stamp_ms, intr, depth_scale_m, arrival_s)


class _LiveBackend:
    live = True

    def __init__(self, cfg: RealSenseConfig):
        self.cfg = cfg
        self.name = "realsense"
        self._pipe: Any = None
        self._scale = 0.001
        self._filters: list[Any] = []

    def start(self) -> None:
        import pyrealsense2 as rs

        ctx = rs.context()
        serials = [d.get_info(rs.camera_info.serial_number) for d in ctx.query_devices()]
        if not serials:
            raise CameraNotFoundError(
                "No RealSense camera found. Check that the D455 is plugged into a USB 3 port with a USB 3 cable, "
                "that `rs-enumerate-devices` lists it, and that the udev rules (99-realsense-libusb.rules) give "
                "this user access. To run without a camera, play a recording or use --sensing camera in sim.")
        if self.cfg.serial and self.cfg.serial not in serials:
            raise CameraNotFoundError(f"RealSense {self.cfg.serial} not found; connected: {', '.join(serials)}. "
                                      "Fix realsense.serial in the config (empty = first camera).")
        c = self.cfg
        config = rs.config()
        config.enable_device(c.serial or serials[0])
        config.enable_stream(rs.stream.depth, c.width_px, c.height_px, rs.format.z16, c.fps)
        pipe = rs.pipeline(ctx)
        try:
            profile = pipe.start(config)
        except RuntimeError as exc:
            raise CameraNotFoundError(
                f"RealSense {c.serial or serials[0]} cannot stream z16 {c.width_px}x{c.height_px} at {c.fps} fps "
                f"({exc}). Is it on a USB 2 link? Check the cable, or pick a mode the camera lists.") from exc
        self._pipe = pipe
        self._scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        self._filters = make_filters(c)
        self.name = f"realsense:{c.serial or serials[0]}"

    def wait(self, timeout_ms: int, clock: Callable[[], float]) -> RawDepth | None:
        ok, frames = self._pipe.try_wait_for_frames(timeout_ms)
        if not ok:
            raise TimeoutError(f"frame didn't arrive within {timeout_ms} ms")
        arrival = clock()
        return _raw_depth(frames.get_depth_frame(), self._filters, self._scale, arrival)

    def reset(self) -> None:
        import pyrealsense2 as rs

        self.stop()
        for dev in rs.context().query_devices():
            if not self.cfg.serial or dev.get_info(rs.camera_info.serial_number) == self.cfg.serial:
                dev.hardware_reset()
                break
        time.sleep(self.cfg.reset_wait_s)  # the I/O shell's one sleep: USB re-enumeration takes seconds
        try:
            self.start()
        except CameraNotFoundError:
            pass  # not back yet: the next wait times out and the source tries again (bounded)

    def stop(self) -> None:
        if self._pipe is not None:
            try:
                self._pipe.stop()
            except RuntimeError:
                pass  # already stopped (e.g. the device vanished)
            self._pipe = None
