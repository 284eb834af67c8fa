"""systemd's notify protocol: ``READY=1``, ``STATUS=...``, ``WATCHDOG=1`` as one datagram to ``$NOTIFY_SOCKET``.

Written by hand rather than with python-systemd or sdnotify: the protocol is one AF_UNIX datagram (sd_notify(3)),
and the Jetson image then needs no extra package. ``NOTIFY_SOCKET`` is a filesystem path or, starting with ``@``,
a name in the abstract namespace. Without it (not under systemd, or a unit without ``Type=notify``) every call does
nothing. A failed send is logged once and never raised: systemd not hearing us must not stop a flight.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import threading
from collections.abc import Mapping

log = logging.getLogger(__name__)


def notify_address(env: Mapping[str, str] | None = None) -> str | None:
    """The socket address ``$NOTIFY_SOCKET`` names ('@' turned into the abstract namespace's NUL), or None."""
    addr = (os.environ if env is None else env).get("NOTIFY_SOCKET", "")
    if not addr:
        return None
    if addr.startswith("@"):
        return "\0" + addr[1:]
    if not addr.startswith("/"):
        log.warning("NOTIFY_SOCKET %r is no AF_UNIX socket (only paths and @names are supported)", addr)
        return None
    return addr


def notify(state: str, env: Mapping[str, str] | None = None) -> bool:
    """Send ``state`` (e.g. ``"READY=1"``, newline-separated assignments) once; True if it went out."""
    addr = notify_address(env)
    if addr is None:
        return False
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as s:
            s.sendto(state.encode(), addr)
    except OSError as exc:
        log.warning("systemd notify %r failed: %s", state.split("\n")[0], exc)
        return False
    return True


class Notifier:
    """The application's side of the protocol: one socket, kept open; thread-safe (the loop guard uses it too).

    ``watchdog_interval_s``: ``WATCHDOG=1`` is sent at most this often; from ``$WATCHDOG_USEC`` (half of it, as
    sd_watchdog_enabled(3) advises) when systemd set it for this process, else 1 s."""

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        env = os.environ if env is None else env
        self.address = notify_address(env)
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        mine = not pid or pid == str(os.getpid())
        self.watchdog_interval_s = int(usec) / 2e6 if usec.isdigit() and int(usec) > 0 and mine else 1.0
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()
        self._last_ping = -math.inf
        self._warned = False
        self._ready = False
        self.sent: int = 0

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def send(self, state: str) -> bool:
        if self.address is None:
            return False
        with self._lock:
            try:
                if self._sock is None:
                    self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.sendto(state.encode(), self.address)
            except OSError as exc:
                if not self._warned:
                    log.warning("systemd notify to %r failed: %s", self.address, exc)
                    self._warned = True
                return False
            self.sent += 1
            return True

    def ready(self, status: str | None = None) -> bool:
        self._ready = True
        return self.send("READY=1" + (f"\nSTATUS={_one_line(status)}" if status else ""))

    def status(self, text: str) -> bool:
        return self.send(f"STATUS={_one_line(text)}")

    def watchdog(self, now_s: float) -> bool:
        """``WATCHDOG=1`` if the last one is ``watchdog_interval_s`` old (``now_s``: any monotonic clock); none
        before :meth:`ready` (systemd arms its watchdog at READY=1)."""
        if self.address is None or not self._ready or now_s - self._last_ping < self.watchdog_interval_s:
            return False
        self._last_ping = now_s
        return self.send("WATCHDOG=1")

    def close(self) -> None:
        with self._lock:
            if self._sock is not None:
                self._sock.close()
                self._sock = None


def _one_line(text: str) -> str:
    return " ".join(str(text).split())
