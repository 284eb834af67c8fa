"""The recording folder on disk: the file a recording writes through (counted, synced on flush), the new file's
name, and the rotation that makes room for it."""

from __future__ import annotations

import logging
import os
from datetime import datetime
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

MB = 1_000_000
"""The unit of ``max_file_mb`` and ``max_folder_mb``: 10^6 bytes."""


class CountingFile:
    """The recording's file for mcap's Writer, counting what was written (the file cap) without a seek."""

    def __init__(self, f: Any) -> None:
        self._f = f
        self.bytes = 0

    def write(self, data: bytes) -> int:
        self._f.write(data)
        self.bytes += len(data)
        return len(data)

    def tell(self) -> int:
        return self.bytes

    def flush(self) -> None:
        self._f.flush()
        # without fsync a power cut (a battery thrown off in a crash) loses what the page cache still holds
        os.fsync(self._f.fileno())

    def close(self) -> None:
        if self._f.closed:
            return
        try:
            self.flush()
        finally:
            self._f.close()


def rotate(folder: str | os.PathLike[str], cfg: Any) -> list[Path]:
    """Delete the folder's oldest recordings (``*.mcap``, by modification time) until they take at most
    ``max_folder_mb`` less ``max_file_mb`` (``cfg``: a ``recorder.writer.RecorderConfig``, not imported here: the
    writer imports this module): room for the recording about to start. Returns the files deleted."""
    folder = Path(folder)
    found = []
    try:
        for path in folder.glob("*.mcap"):
            st = path.stat()
            found.append((st.st_mtime, path.name, path, st.st_size))
    except OSError:  # no folder yet (nothing to rotate), or it cannot be read (start will say so)
        return []
    budget = (cfg.max_folder_mb - cfg.max_file_mb) * MB
    total = sum(size for *_, size in found)
    deleted = []
    for _, _, path, size in sorted(found):
        if total <= budget:  # room for one more file at its cap
            break
        try:
            path.unlink()
            deleted.append(path)
        except FileNotFoundError:
            pass
        except OSError as exc:
            log.warning("recorder: cannot delete %s to make room: %s", path, exc)
            continue
        total -= size
    return deleted


def new_recording_path(folder: str | os.PathLike[str], now: datetime | None = None) -> Path:
    """``folder/flight-YYYYmmdd-HHMMSS.mcap`` (local time), with ``-1``, ``-2``... when that name is taken."""
    stem = f"flight-{(now or datetime.now()):%Y%m%d-%H%M%S}"
    path = Path(folder) / f"{stem}.mcap"
    n = 0
    while path.exists():
        n += 1
        path = Path(folder) / f"{stem}-{n}.mcap"
    return path
