"""Read a recording back, also one that a crash or SIGKILL cut short.

mcap's StreamReader reads front to back without seeking, so a file without its summary and footer still reads;
this module makes it stop cleanly at the last complete record: mcap's reader takes a short read for data (a cut
chunk then fails in zstd, or a cut length field in struct), so the file it sees here refuses short reads.
Every message of a chunk comes only after the whole chunk has been read and its CRC checked: a cut file gives
the messages up to its last complete chunk, ``truncated=True``.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.records import Channel, Footer, Header, Message, Metadata
from mcap.stream_reader import StreamReader

from recorder.png16 import decode_png16
from recorder.topics import DEPTH_TOPIC
from recorder.writer import LIBRARY, RECORDER_METADATA

MAGIC = b"\x89MCAP0\r\n"


class RecordingError(ValueError):
    """A recording cannot be read, or lacks what was asked of it; the message says which file and why."""


@dataclass(frozen=True)
class Recording:
    """What :func:`read_recording` read."""

    path: Path
    messages: dict[str, list[dict[str, Any]]]
    """Topic -> its messages in log order, each the decoded JSON object; a ``/camera/depth`` message has its
    frame as a uint16 array in ``image`` (not ``data``) and, when the recorder's clock is known, its app-clock ``t``."""
    truncated: bool
    """The file ends without its footer (a crash, SIGKILL, power cut) or with a damaged record."""
    complete_until_s: float | None
    """The latest app-clock ``t`` (s) among the messages read; None without any."""
    end_reason: str
    """"footer", or where and why reading stopped, e.g. "truncated after 1234567 bytes of 1300000"."""
    metadata: dict[str, dict[str, str]]


class _Cut(Exception):
    """The file ends inside a record."""


class _Exact:
    """The file for mcap's StreamReader: a read that comes up short is the file's end, not a short record."""

    def __init__(self, f: IO[bytes], size: int) -> None:
        self._f = f
        self._left = size
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        if n is None or n < 0:
            n = self._left
        if n > self._left:  # also spares a damaged length field a huge allocation
            raise _Cut()
        data = self._f.read(n)
        if len(data) < n:  # the file shrank under us
            raise _Cut()
        self._left -= n
        self.pos += n
        return data


def read_recording(path: str | os.PathLike[str], topics: Iterable[str] | None = None,
                   require: Iterable[str] = ()) -> Recording:
    """The messages of ``topics`` (all JSON topics when None) from a flightstack recording; RecordingError when
    the file is missing, empty, not MCAP, damaged in a message, or has no message on a topic of ``require``."""
    path = Path(path)
    require = tuple(require)
    wanted = None if topics is None else {*topics, *require}
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            _check_start(path, f.read(len(MAGIC)), size)
            f.seek(0)
            return _read(path, _Exact(f, size), size, wanted, require)
    except FileNotFoundError:
        raise RecordingError(f"{path} does not exist: no such recording") from None
    except IsADirectoryError:
        raise RecordingError(f"{path} is a directory, not an MCAP recording") from None
    except OSError as exc:
        raise RecordingError(f"{path} cannot be read: {exc.strerror or exc}") from None


def _check_start(path: Path, head: bytes, size: int) -> None:
    if size == 0:
        raise RecordingError(f"{path} is empty (0 bytes): not an MCAP recording")
    if len(head) < len(MAGIC) and MAGIC.startswith(head):
        raise RecordingError(f"{path} ends after {size} bytes, inside the MCAP magic: nothing was recorded")
    if head != MAGIC:
        raise RecordingError(f"{path} is not an MCAP file (starts with {head!r})")


def _read(path: Path, f: _Exact, size: int, wanted: set[str] | None, require: tuple[str, ...]) -> Recording:
    channels: dict[int, Channel] = {}
    metadata: dict[str, dict[str, str]] = {}
    messages: dict[str, list[dict[str, Any]]] = {t: [] for t in sorted(wanted or ())}
    library: str | None = None
    footer = False
    good = 0
    latest_s: float | None = None
    records = StreamReader(f, validate_crcs=True, record_size_limit=size).records
    try:
        for record in records:
            good = f.pos  # the reader hands a record (a chunk's, at the chunk's end) only once it is complete
            if isinstance(record, Channel):
                channels[record.id] = record
                if wanted is None or record.topic in wanted:
                    _check_encoding(path, record, explicit=wanted is not None)
                    if record.message_encoding == "json":
                        messages.setdefault(record.topic, [])
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None or channel.topic not in messages:
                    continue
                msg = _decode(path, channel.topic, len(messages[channel.topic]), record, metadata)
                messages[channel.topic].append(msg)
                t = msg.get("t")
                if isinstance(t, (int, float)) and not isinstance(t, bool):
                    latest_s = t if latest_s is None else max(latest_s, t)
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Header):
                library = record.library
            elif isinstance(record, Footer):
                footer = True
        end_reason = "footer"
    except (RecordingError, OSError):  # a bad message, or the disk: not a cut file
        raise
    except _Cut:
        if footer:
            end_reason = "footer (its closing magic is cut)"
        elif good == size:  # the writer's last flush ended on a record: it was not closed, nothing was cut
            end_reason = f"truncated after {size} bytes: no footer (the recording was not closed)"
        else:
            end_reason = f"truncated after {good} bytes of {size}"
    except Exception as exc:  # mcap, zstd or struct on a damaged record: keep what was complete before it
        end_reason = f"damaged after {good} bytes of {size}: {type(exc).__name__}: {exc}"
    got = Recording(path=path, messages=messages, truncated=not footer, complete_until_s=latest_s,
                    end_reason=end_reason, metadata=metadata)
    _check_required(got, require, library)
    return got


def _check_required(got: Recording, require: tuple[str, ...], library: str | None) -> None:
    for topic in require:
        if got.messages.get(topic):
            continue
        details = [f"its writer: {library!r}" if library not in (None, LIBRARY) else "",
                   got.end_reason if got.truncated else ""]
        extra = "; ".join(d for d in details if d)
        when = "before planning began" if topic == "/planner/step" else f"before anything was logged on {topic}"
        raise RecordingError(f"{got.path} has no {topic} messages: recorded by something other than flightstack, "
                             f"or {when}" + (f" ({extra})" if extra else ""))


def _check_encoding(path: Path, channel: Channel, explicit: bool) -> None:
    if explicit and channel.message_encoding != "json":
        raise RecordingError(f"{path}: {channel.topic} is encoded as {channel.message_encoding!r}, not JSON: "
                             f"not a flightstack recording")


def _decode(path: Path, topic: str, index: int, record: Message,
            metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    try:
        msg = json.loads(record.data)
    except ValueError as exc:  # UnicodeDecodeError is one too
        raise RecordingError(f"{path}: {topic} message {index} is not valid JSON ({exc})") from None
    if not isinstance(msg, dict):
        raise RecordingError(f"{path}: {topic} message {index} is a JSON {type(msg).__name__}, not an object")
    if topic == DEPTH_TOPIC:
        _decode_depth(path, index, msg)
        offset = metadata.get(RECORDER_METADATA, {}).get("wall_offset_s")
        if offset is not None and "t" not in msg:
            try:
                msg["t"] = (record.log_time - round(float(offset) * 1e9)) * 1e-9
            except ValueError:
                pass  # a foreign metadata record of that name: no app clock then
    return msg


def _decode_depth(path: Path, index: int, msg: dict[str, Any]) -> None:
    if msg.get("format") != "png" or not isinstance(msg.get("data"), str):
        raise RecordingError(f"{path}: {DEPTH_TOPIC} message {index} is not a base64 PNG "
                             f"(format {msg.get('format')!r})")
    try:
        msg["image"] = decode_png16(base64.b64decode(msg.pop("data"), validate=True))
    except (binascii.Error, ValueError) as exc:
        raise RecordingError(f"{path}: {DEPTH_TOPIC} message {index}: its image does not decode ({exc})") from None
