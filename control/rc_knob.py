"""The RC RTG knob: one RC channel's pulse (1000–2000 µs) read as a knob position 0..1 (0 = the safe end,
1 = the efficient end), which the model card's :class:`planner.dt.card.RTGKnob` turns into an RTG.

Shaping: a deadband at each end of the travel (so the knob's mechanical end stops, which rarely reach exactly
1000/2000 µs, read as exactly safe or efficient) and none around the centre — the knob is a continuous trade-off
with no neutral position, so every centre value means something. Then a first-order low-pass (RC jitter of a few
µs must not ripple into the RTG).

Failing safe: the position goes straight to 0 (the safe end, unfiltered) when the channel is unused (UINT16_MAX or
0, or beyond ``chancount``), when RC is lost (rssi 0 or too few channels) or when no RC_CHANNELS came for
``timeout_s``. When it comes back, the filter starts again from the safe end.

The pure core (:class:`RCKnob`) is fed ``(stamp_s, channels, rssi)``; :func:`follow_rc_channels` is the adapter
that feeds it RC_CHANNELS through MAVSDK's MavlinkDirect plugin. MAVSDK rather than pymavlink: the companion keeps
one MAVLink connection to PX4 (MAVSDK's), and a second pymavlink socket would need mavlink-router or a second PX4
link just to read one message MAVSDK already receives.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

from planner.dt.card import RTGKnob

UNUSED_PULSES = (0, 65535)
"""RC_CHANNELS' markers for a channel with no value (UINT16_MAX; some receivers send 0)."""
RSSI_UNKNOWN = 255
"""RC_CHANNELS.rssi when the receiver does not report a signal strength (not a loss)."""


class KnobStatus(str, Enum):
    OK = "ok"
    NEVER = "never"
    """No RC_CHANNELS received yet."""
    STALE = "stale"
    """The last RC_CHANNELS is older than the timeout."""
    LOST = "lost"
    """RC reported lost: rssi 0 or too few channels."""
    UNUSED = "unused"
    """The knob's channel carries no value."""


@dataclass(frozen=True)
class RCKnobConfig:
    channel: int = 6
    """RC channel of the knob, 1..18 (FS_RTG_CHAN)."""
    pulse_min_us: float = 1000.0
    """Pulse at the safe end of the travel."""
    pulse_max_us: float = 2000.0
    """Pulse at the efficient end; swap with pulse_min_us for a reversed knob."""
    end_deadband: float = 0.05
    """Share of the travel at each end that reads as that end exactly."""
    tau_s: float = 0.3
    """Low-pass time constant (0: no filter)."""
    timeout_s: float = 0.5
    """RC_CHANNELS older than this reads as stale (PX4 streams it at 5–20 Hz)."""
    min_chancount: int = 4
    """Fewer channels than this reads as RC lost (a receiver in failsafe often reports 0)."""

    def __post_init__(self) -> None:
        if not 1 <= self.channel <= 18:
            raise ValueError(f"rc_knob.channel: RC channels are 1..18, got {self.channel}")
        if self.pulse_min_us == self.pulse_max_us:
            raise ValueError("rc_knob.pulse_min_us and pulse_max_us: must differ")
        if not 0.0 <= self.end_deadband < 0.5:
            raise ValueError(f"rc_knob.end_deadband: must be in [0, 0.5), got {self.end_deadband}")
        for key in ("tau_s", "timeout_s"):
            if getattr(self, key) < 0:
                raise ValueError(f"rc_knob.{key}: must be >= 0, got {getattr(self, key)}")


@dataclass(frozen=True)
class KnobReading:
    stamp_s: float
    """When it was read (the caller's clock)."""
    position: float
    """0 = safe end, 1 = efficient end; 0 whenever status is not OK."""
    status: KnobStatus
    pulse_us: int | None
    """The knob channel's last raw pulse, None when there was none."""
    age_s: float
    """Age of the last RC_CHANNELS (inf before the first)."""


def shape(pulse_us: float, config: RCKnobConfig) -> float:
    """Pulse → knob position 0..1 with the end deadbands (no filter, no loss handling)."""
    x = (pulse_us - config.pulse_min_us) / (config.pulse_max_us - config.pulse_min_us)
    d = config.end_deadband
    if x <= d:
        return 0.0
    if x >= 1.0 - d:
        return 1.0
    return (x - d) / (1.0 - 2.0 * d)


def knob_to_rtg(knob: RTGKnob, position: float) -> float:
    """The RTG at a knob position: the card's safe end at 0, its efficient end at 1, linear between — the
    inverse of ``RTGKnob.share_safe`` (share_safe(knob_to_rtg(k, p)) == 1 - p)."""
    p = min(max(float(position), 0.0), 1.0)
    return knob.safe + p * (knob.efficient - knob.safe)


class RCKnob:
    """The pure core: fed RC_CHANNELS contents, read as a knob position with its status."""

    def __init__(self, config: RCKnobConfig | None = None) -> None:
        self.config = config or RCKnobConfig()
        self._filtered = 0.0
        self._last_stamp: float | None = None
        self._ok_stamp: float | None = None  # the last OK sample the filter ran from
        self._status = KnobStatus.NEVER
        self._pulse: int | None = None

    @property
    def channel(self) -> int:
        return self.config.channel

    def set_channel(self, channel: int) -> None:
        """Read another channel from now on (FS_RTG_CHAN changed); the filter restarts from the safe end."""
        cfg = self.config
        self.config = RCKnobConfig(channel, cfg.pulse_min_us, cfg.pulse_max_us, cfg.end_deadband, cfg.tau_s,
                                   cfg.timeout_s, cfg.min_chancount)
        self._filtered, self._ok_stamp = 0.0, None

    def update(self, stamp_s: float, channels: Sequence[int], rssi: int = RSSI_UNKNOWN,
               chancount: int | None = None) -> KnobReading:
        """Feed one RC_CHANNELS: ``channels`` are chan1_raw..chan18_raw (µs), ``chancount`` defaults to
        ``len(channels)``."""
        cfg = self.config
        count = len(channels) if chancount is None else int(chancount)
        pulse = int(channels[cfg.channel - 1]) if cfg.channel <= len(channels) else None
        self._last_stamp, self._pulse = stamp_s, pulse
        if rssi == 0 or count < cfg.min_chancount:
            self._status = KnobStatus.LOST
        elif pulse is None or pulse in UNUSED_PULSES or cfg.channel > count:
            self._status = KnobStatus.UNUSED
        else:
            self._status = KnobStatus.OK
        if self._status is not KnobStatus.OK:
            self._filtered, self._ok_stamp = 0.0, None
            return self.read(stamp_s)
        target = shape(pulse, cfg)
        if self._ok_stamp is None or stamp_s - self._ok_stamp > cfg.timeout_s:
            # back from a loss or a gap: restart from the safe end, then rise through the filter
            self._filtered, self._ok_stamp = 0.0, stamp_s
        dt = max(stamp_s - self._ok_stamp, 0.0)
        alpha = 1.0 if cfg.tau_s == 0 else 1.0 - math.exp(-dt / cfg.tau_s)
        self._filtered += alpha * (target - self._filtered)
        self._ok_stamp = stamp_s
        return self.read(stamp_s)

    def read(self, now_s: float) -> KnobReading:
        """The knob at ``now_s``: the filtered position, or the safe end with the reason."""
        age = math.inf if self._last_stamp is None else now_s - self._last_stamp
        status = self._status
        if status is KnobStatus.OK and age > self.config.timeout_s:
            status = KnobStatus.STALE
        position = self._filtered if status is KnobStatus.OK else 0.0
        return KnobReading(now_s, position, status, self._pulse, age)


def parse_rc_channels(fields_json: str) -> tuple[list[int], int, int]:
    """RC_CHANNELS as MAVSDK's MavlinkDirect gives it (``fields_json``): channels 1..18 (µs), chancount, rssi."""
    f: dict[str, Any] = json.loads(fields_json)
    return [int(f.get(f"chan{i}_raw", 65535)) for i in range(1, 19)], int(f.get("chancount", 0)), \
        int(f.get("rssi", RSSI_UNKNOWN))


async def follow_rc_channels(mavlink_direct: Any, knob: RCKnob, clock: Callable[[], float] = time.monotonic,
                             on_reading: Callable[[KnobReading], None] | None = None) -> None:
    """Feed ``knob`` every RC_CHANNELS from the autopilot until cancelled. ``mavlink_direct``: a
    ``mavsdk.asyncio.plugins.mavlink_direct.MavlinkDirectAsync`` built on the autopilot's system (its
    ``subscribe_message("RC_CHANNELS")`` yields messages with ``fields_json``). Stamped on arrival with ``clock``."""
    async for msg in mavlink_direct.subscribe_message("RC_CHANNELS"):
        channels, chancount, rssi = parse_rc_channels(msg.fields_json)
        reading = knob.update(clock(), channels, rssi, chancount)
        if on_reading is not None:
            on_reading(reading)
