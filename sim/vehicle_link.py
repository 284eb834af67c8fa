"""The simulated PX4's MAVLink links (UDP, as PX4 SITL's) and the log of when offboard setpoints arrived.

A link binds a local UDP port and sends to a remote port, like PX4 SITL's ``mavlink start -u <local> -o <remote>``:
it sends to ``host:remote_port`` until a packet arrives, then answers whoever sent it (PX4 learns its partner's
address the same way). A link can be dropped for a while (a fault hook): it then neither sends nor receives.
"""

from __future__ import annotations

import bisect
import collections
import socket
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink


class _SendTo:
    """The file-like object pymavlink's encoder writes into: one UDP datagram per message."""

    def __init__(self, link: MavlinkUdpLink):
        self._link = link

    def write(self, buf: bytes) -> None:
        self._link.send_raw(buf)


class MavlinkUdpLink:
    """One MAVLink 2 link over UDP, sending as (sysid, compid)."""

    def __init__(self, name: str, host: str, remote_port: int, local_port: int = 0, sysid: int = 1,
                 compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1):
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind((host, local_port))
        self.local_port = self.sock.getsockname()[1]
        self.peer: tuple[str, int] = (host, remote_port)
        self._lock = threading.Lock()  # the encoder's sequence number is shared by the sim and receive threads
        self._tx = mavlink.MAVLink(_SendTo(self), srcSystem=sysid, srcComponent=compid)
        self._rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._rx.robust_parsing = True  # a message this dialect does not know is skipped, not an exception
        self._dropped_until = 0.0

    def drop(self, duration_s: float) -> None:
        """Neither send nor receive for ``duration_s`` (a cable pulled out)."""
        self._dropped_until = time.monotonic() + duration_s

    @property
    def dropped(self) -> bool:
        return time.monotonic() < self._dropped_until

    def send(self, msg) -> None:
        with self._lock:
            self._tx.send(msg)

    def send_raw(self, buf: bytes) -> None:
        """One datagram as it is (forwarding keeps the sender's system, component and sequence)."""
        if self.dropped:
            return
        try:
            self.sock.sendto(buf, self.peer)
        except OSError:  # nobody listening yet (ICMP port unreachable) or the socket is closing
            pass

    def receive(self) -> list:
        """The messages of every datagram waiting on the socket (none while dropped: they are read and lost)."""
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # ICMP port unreachable from an earlier send, or closed
                return out
            if self.dropped:
                continue
            self.peer = addr
            for msg in self._rx.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    out.append(msg)

    def close(self) -> None:
        self.sock.close()


class SetpointLog:
    """When each offboard setpoint arrived (time.monotonic()), bounded to the newest ``maxlen``."""

    def __init__(self, maxlen: int = 100_000):
        self._stamps: collections.deque[float] = collections.deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def add(self, stamp_s: float) -> None:
        with self._lock:
            self._stamps.append(stamp_s)

    def last(self) -> float | None:
        with self._lock:
            return self._stamps[-1] if self._stamps else None

    def stream_started(self, now_s: float, max_gap_s: float) -> float | None:
        """When the current unbroken stream began (no gap over ``max_gap_s``, the last one no older); None: none."""
        with self._lock:
            stamps = list(self._stamps)[-2000:]
        if not stamps or now_s - stamps[-1] > max_gap_s:
            return None
        start = stamps[-1]
        for earlier in reversed(stamps[:-1]):
            if start - earlier > max_gap_s:
                break
            start = earlier
        return start

    def stats(self, window_s: float | None = None, now_s: float | None = None,
              between: tuple[float, float] | None = None) -> dict:
        """Rate and inter-arrival intervals of the setpoints (of the last ``window_s`` seconds, of those that
        arrived ``between`` two time.monotonic() stamps, or of all).

        Keys: count, rate_hz (count - 1 over the span first to last), interval_p50_s, interval_p99_s,
        interval_max_s, last_age_s (None where there are too few setpoints to say)."""
        now_s = time.monotonic() if now_s is None else now_s
        with self._lock:
            stamps = list(self._stamps)
        if window_s is not None:
            stamps = stamps[bisect.bisect_left(stamps, now_s - window_s):]
        if between is not None:
            stamps = stamps[bisect.bisect_left(stamps, between[0]):bisect.bisect_right(stamps, between[1])]
        out: dict = {"count": len(stamps), "rate_hz": None, "interval_p50_s": None, "interval_p99_s": None,
                     "interval_max_s": None, "last_age_s": now_s - stamps[-1] if stamps else None}
        if len(stamps) >= 2:
            dt = np.diff(np.asarray(stamps))
            out.update(rate_hz=float(len(dt) / (stamps[-1] - stamps[0])) if stamps[-1] > stamps[0] else None,
                       interval_p50_s=float(np.percentile(dt, 50)), interval_p99_s=float(np.percentile(dt, 99)),
                       interval_max_s=float(dt.max()))
        return out
