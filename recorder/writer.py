"""The recorder: every topic of a flight into one MCAP file, without ever holding up the flight.

The caller's side, :meth:`Recorder.log` and :meth:`Recorder.log_depth`, only puts the message on a bounded queue
(full: the message is dropped and counted). One daemon thread does the rest: JSON, the depth frames' PNG, the
MCAP chunks, and a flush at least every ``flush_s`` so that a crash or SIGKILL loses at most that much (the
reader reads a cut file up to its last complete chunk). A full disk or an I/O error stops the recording, says so
once through ``on_error`` and drops what follows; the flight goes on.

Times: every message's ``t`` is seconds on the application's monotonic clock; its MCAP log time is
``t + wall_offset_s`` in ns (wall time, which Foxglove shows). The offset is fixed when the recorder is made,
so a wall-clock jump in flight (NTP, GPS time) does not tear the recording's timeline.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import logging
import math
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.writer import CompressionType, Writer

from recorder.folder import MB, CountingFile
from recorder.png16 import encode_png16
from recorder.topics import DEPTH_TOPIC, STATUS_TOPIC, TOPICS

log = logging.getLogger(__name__)

DEPTH_MODES = ("sampled", "full", "off")
LIBRARY = "flightstack"
RECORDER_METADATA = "flightstack.recorder"
"""The metadata record the recorder adds itself: the clock (``wall_offset_s``) that turns log times back into t."""
_DEPTH_QUEUED_MAX = 64
"""Depth frames waiting for the writer thread at most (~2 s of a 30 Hz camera): a full frame is ~0.6 MB, and a
queue of ``queue_max`` of them behind a stalled disk would take gigabytes of the Jetson's shared memory."""
_STOP = object()


@dataclass(frozen=True)
class RecorderConfig:
    folder: str = "recordings"
    """Where recordings go; a relative path is relative to the working directory (the application resolves it)."""
    max_file_mb: float = field(default=2048.0, metadata={"min": 1.0})
    """A recording stops when its file passes this (MB, 10^6 bytes)."""
    max_folder_mb: float = field(default=16384.0, metadata={"min": 1.0})
    """Before a recording starts, :func:`rotate` deletes the folder's oldest recordings until they take at most
    this less ``max_file_mb`` (room for the new one)."""
    flush_s: float = field(default=0.5, metadata={"min": 0.05, "max": 5.0})
    """A chunk is closed and flushed at least this often: what a crash loses at most."""
    queue_max: int = field(default=4096, metadata={"min": 1})
    """Messages waiting for the writer thread at most; more are dropped (and counted)."""
    png_level: int = field(default=1, metadata={"min": 0, "max": 9})
    """zlib level of the depth frames' PNG (1: fast; the writer thread shares the Jetson's CPU with the flight)."""
    depth: str = field(default="sampled", metadata={"choices": DEPTH_MODES})
    """What the application passes to :meth:`Recorder.log_depth`: the frame at the fusion stride (sampled),
    the whole frame (full), or nothing (off: ``log_depth`` does nothing)."""

    def __post_init__(self) -> None:
        if self.max_folder_mb < self.max_file_mb:
            raise ValueError(f"recorder.max_folder_mb: must be at least max_file_mb ({self.max_file_mb:g}), "
                             f"got {self.max_folder_mb:g}")


@dataclass(frozen=True)
class RecorderStats:
    """What a recording holds, from :meth:`Recorder.close` (or :meth:`Recorder.stats` while it runs)."""

    path: Path
    messages: int
    """Messages written."""
    dropped: int
    """Messages not written: the queue was full, the recording had stopped, or a value could not be recorded."""
    bytes: int
    """Bytes written to the file."""
    error: str | None
    """Why the recording stopped early (an I/O error, the file cap); None when it ran until close."""
    duration_s: float
    """From start to close (or to now)."""


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types: numpy arrays and scalars to lists and numbers, dataclasses to objects,
    enums to their names, NaN and infinities to None (JSON has no NaN). TypeError for anything else."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (str, int)):  # bool is an int
        return value
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, Enum):
        return value.name
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    raise TypeError(f"cannot record a {type(value).__name__} ({value!r:.60})")


class Recorder:
    """One recording: ``Recorder(path, cfg).start()``, then ``log``/``log_depth`` from anywhere, then ``close()``.

    ``on_error(text)`` is called once when the recording stops early, from the writer thread (or from
    ``start``'s caller when the file cannot be opened): make it thread-safe, e.g. ``loop.call_soon_threadsafe``.
    A message is serialized later, in the writer thread: pass a dict (and arrays) that the caller no longer
    changes.
    """

    def __init__(self, path: str | os.PathLike[str], cfg: RecorderConfig = RecorderConfig(),
                 on_error: Callable[[str], None] | None = None, wall_offset_s: float | None = None) -> None:
        self.path = Path(path)
        self.cfg = cfg
        self.wall_offset_s = time.time() - time.monotonic() if wall_offset_s is None else float(wall_offset_s)
        # in ns apart from t: (t + offset) * 1e9 as one float would keep only 256 ns steps at today's epoch
        self._offset_ns = round(self.wall_offset_s * 1e9)
        self.error: str | None = None
        """Why the recording stopped early, once it has."""
        self._on_error = on_error
        self._stop_text: str | None = None
        self._notified = False
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=cfg.queue_max)
        self._count_lock = threading.Lock()
        self._close_lock = threading.Lock()
        self._dropped = 0
        self._depth_queued = 0
        self._messages = 0
        self._accepting = False
        self._file: CountingFile | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._warned: set[str] = set()
        self._thread: threading.Thread | None = None
        self._started_s: float | None = None
        self._closed: RecorderStats | None = None

    @property
    def on_error(self) -> Callable[[str], None] | None:
        """Called once with "recording stopped: ..." when the recording stops early; set after ``start`` too (it
        is then called at once, from the setter's thread, if the recording has already stopped)."""
        return self._on_error

    @on_error.setter
    def on_error(self, fn: Callable[[str], None] | None) -> None:
        self._on_error = fn
        self._notify()

    # -- the caller's side: never blocks, never raises for I/O

    def log(self, topic: str, msg: dict[str, Any]) -> None:
        """Queue ``msg`` (a JSON-able dict with its app-clock ``t`` in s) on ``topic``; dropped if the queue is full."""
        if topic not in TOPICS:
            raise ValueError(f"recorder: unknown topic {topic!r} (known: {', '.join(TOPICS)})")
        if topic == DEPTH_TOPIC:
            raise ValueError(f"recorder: {DEPTH_TOPIC} takes log_depth(t, seq, units), not log")
        self._put((topic, _check_t(topic, msg.get("t")), msg))

    def log_depth(self, t: float, seq: int, units: np.ndarray, frame_id: str = "camera") -> None:
        """Queue a depth frame (2-D uint16, the camera's units) taken at app-clock ``t`` s; PNG in the writer thread."""
        if self.cfg.depth == "off":
            return
        if not isinstance(units, np.ndarray) or units.ndim != 2 or units.dtype != np.uint16:
            what = f"{units.dtype} array of shape {units.shape}" if isinstance(units, np.ndarray) else type(units)
            raise ValueError(f"recorder: a depth frame is a 2-D uint16 array, got a {what}")
        t = _check_t(DEPTH_TOPIC, t)
        with self._count_lock:
            if self._depth_queued >= _DEPTH_QUEUED_MAX:
                self._dropped += 1
                return
            self._depth_queued += 1
        # a copy: the camera reuses its buffers, and the frame is encoded later
        if not self._put((DEPTH_TOPIC, t, (int(seq), units.copy(), str(frame_id)))):
            with self._count_lock:
                self._depth_queued -= 1

    def _put(self, item: tuple[str, float, Any]) -> bool:
        if self._accepting:
            try:
                self._queue.put_nowait(item)
                return True
            except queue.Full:
                pass
        with self._count_lock:
            self._dropped += 1
        return False

    # -- start and close

    def start(self, metadata: dict[str, dict[str, str]] | None = None) -> Recorder:
        """Open the file (and its folder), write the header, schemas, channels and ``metadata`` records, and start
        the writer thread. A file that cannot be opened stops the recording as an I/O error does: ``on_error``."""
        if self._started_s is not None:
            raise RuntimeError(f"recorder: {self.path} was already started")
        self._started_s = time.monotonic()
        records = {**(metadata or {}), RECORDER_METADATA: {
            "wall_offset_s": repr(self.wall_offset_s),
            "clock": "t: time.monotonic() in s; MCAP log time: (t + wall_offset_s) * 1e9 ns",
            "depth": self.cfg.depth,
        }}
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = CountingFile(open(self.path, "wb"))  # the writer thread closes it
            self._writer = Writer(self._file, compression=CompressionType.ZSTD)
            self._writer.start(profile="", library=LIBRARY)
            for topic, (name, schema) in TOPICS.items():
                schema_id = self._writer.register_schema(name, "jsonschema", json.dumps(schema).encode())
                self._channels[topic] = self._writer.register_channel(topic, "json", schema_id)
                self._sequence[topic] = 0
            for name, data in records.items():
                self._writer.add_metadata(str(name), {str(k): str(v) for k, v in data.items()})
            self._file.flush()
        except (OSError, McapError) as exc:
            self._stop(f"recording stopped: {exc}", exc)
            return self
        self._accepting = True
        self._thread = threading.Thread(target=self._run, name=f"recorder {self.path.name}", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout_s: float = 10.0) -> RecorderStats:
        """Write what is queued, the summary and footer, close the file; idempotent. Waits ``timeout_s`` at most
        for the writer thread (a hung disk): the stats then say so and the file is left as a crash leaves it."""
        with self._close_lock:
            if self._closed is not None:
                return self._closed
            self._accepting = False
            if self._thread is not None:
                deadline = time.monotonic() + timeout_s
                try:
                    self._queue.put(_STOP, timeout=timeout_s)
                except queue.Full:
                    pass
                self._thread.join(max(0.0, deadline - time.monotonic()))
                if self._thread.is_alive() and self.error is None:
                    self.error = f"the writer thread did not finish within {timeout_s:g} s (disk hung?)"
            self._closed = self.stats()
            return self._closed

    def stats(self) -> RecorderStats:
        """What the recording holds so far."""
        started = self._started_s
        return RecorderStats(path=self.path, messages=self._messages, dropped=self._dropped,
                             bytes=self._file.bytes if self._file is not None else 0, error=self.error,
                             duration_s=0.0 if started is None else time.monotonic() - started)

    # -- the writer thread

    def _run(self) -> None:
        next_flush_s = time.monotonic() + self.cfg.flush_s
        dirty = False
        while True:
            wait_s = None if self._writer is None else max(0.0, next_flush_s - time.monotonic())
            try:
                item = self._queue.get(timeout=wait_s)
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if item is not None and item[0] == DEPTH_TOPIC:
                with self._count_lock:
                    self._depth_queued -= 1
            if self._writer is None:  # stopped: drain and count
                if item is not None:
                    with self._count_lock:
                        self._dropped += 1
                continue
            try:
                if item is not None:
                    dirty = self._write(*item) or dirty
                if time.monotonic() >= next_flush_s:
                    if dirty:
                        self._writer.flush()
                        dirty = False
                    next_flush_s = time.monotonic() + self.cfg.flush_s
                if self._file is not None and self._file.bytes >= self.cfg.max_file_mb * MB:
                    self._stop_at_cap()
            except Exception as exc:  # an I/O error, or a bug: the recording stops, the flight must not
                self._stop(f"recording stopped: {exc}", exc)
        self._finish()

    def _write(self, topic: str, t: float, payload: Any) -> bool:
        """Add one message to the chunk in progress; False when its value cannot be recorded (dropped)."""
        assert self._writer is not None
        try:
            data = self._encode(topic, t, payload)
        except (TypeError, ValueError) as exc:
            with self._count_lock:
                self._dropped += 1
            if topic not in self._warned:  # once per topic: a bad field repeats at the loop's rate
                self._warned.add(topic)
                log.warning("recorder: dropping a %s message: %s", topic, exc)
            return False
        log_time_ns = self._log_time_ns(t)
        self._writer.add_message(self._channels[topic], log_time=log_time_ns, data=data,
                                 publish_time=log_time_ns, sequence=self._sequence[topic])
        self._sequence[topic] += 1
        self._messages += 1
        return True

    def _encode(self, topic: str, t: float, payload: Any) -> bytes:
        if topic == DEPTH_TOPIC:
            seq, units, frame_id = payload
            wall_ns = self._log_time_ns(t)
            head = json.dumps({"timestamp": {"sec": wall_ns // 1_000_000_000, "nsec": wall_ns % 1_000_000_000},
                               "frame_id": frame_id, "format": "png"}, separators=(",", ":"))
            data = base64.b64encode(encode_png16(units, self.cfg.png_level))
            # spliced, not json.dumps: base64 needs no escaping, and scanning ~1 MB for it held the GIL ~3 ms
            return b"".join((head[:-1].encode(), b',"data":"', data, b'","seq":', str(seq).encode(), b"}"))
        msg = jsonable({"t": t, **{k: v for k, v in payload.items() if k != "t"}})  # t first, as the schemas say
        return json.dumps(msg, allow_nan=False, separators=(",", ":")).encode()

    def _log_time_ns(self, t: float) -> int:
        return max(0, self._offset_ns + round(t * 1e9))

    def _stop_at_cap(self) -> None:
        text = f"recording stopped: file cap {self.cfg.max_file_mb:g} MB reached"
        self._write(STATUS_TOPIC, time.monotonic(), {"text": text})  # the recording says why it ends
        self._finish()
        self._stop(text, None)

    def _stop(self, text: str, exc: BaseException | None) -> None:
        """Stop recording for good: drop what follows, and say why once."""
        self._accepting = False  # log() drops (and counts) from now on
        if exc is not None:
            self._close_file()
        self._writer = None
        if self.error is not None:
            return
        self.error = text.removeprefix("recording stopped: ")
        self._stop_text = text
        log.error("recorder: %s (%s)", text, self.path)
        self._notify()

    def _notify(self) -> None:
        with self._count_lock:  # once, whether the stop or the setter comes second
            fn, text = self._on_error, self._stop_text
            if fn is None or text is None or self._notified:
                return
            self._notified = True
        try:
            fn(text)
        except Exception:
            log.exception("recorder: on_error failed")

    def _finish(self) -> None:
        """The summary and footer, then close; an error here is still an error of the recording."""
        try:
            if self._writer is not None:
                self._writer.finish()
                self._writer = None
                if self._file is not None:
                    self._file.close()  # its flush and fsync can fail too: the footer is then not on disk
        except Exception as exc:
            self._stop(f"recording stopped: {exc}", exc)
        self._close_file()

    def _close_file(self) -> None:
        if self._file is None:
            return
        try:
            self._file.close()
        except OSError:
            pass  # the data it could not write is already reported; the descriptor is closed regardless


def _check_t(topic: str, t: Any) -> float:
    if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) or not math.isfinite(t):
        raise ValueError(f"recorder: a {topic} message needs its app-clock time 't' in s, got {t!r}")
    return float(t)
