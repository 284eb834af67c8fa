"""Offboard setpoint streaming: the current quintic plan sampled at a fixed rate into position + velocity +
acceleration NED setpoints and a yaw, sent through a small ``send`` callable.

Hazard (docs: ARCHITECTURE "Vehicle link"): MAVSDK's offboard plugin re-sends the last setpoint by itself at
about 20 Hz. If this streamer stops or hangs while PX4 is in offboard, PX4 keeps receiving a fresh-looking stale
setpoint and stays in offboard — its own offboard-loss failsafe (COM_OF_LOSS_T) never fires. A watchdog must
watch :attr:`SetpointStreamer.last` (its ``stamp_s``) and :meth:`SetpointStreamer.stats` and switch the vehicle to
hold (and systemd must be able to kill the service) when the stream stalls.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

import numpy as np

from control.setpoints import SetpointConfig, heading, sample
from planner.trajectory import Trajectory

log = logging.getLogger(__name__)

Sender = Callable[[np.ndarray, np.ndarray, np.ndarray, float], Awaitable[None]]
"""``send(pos_ned_m, vel_ned_m_s, acc_ned_m_s2, yaw_deg)``: one setpoint out (degrees at the MAVSDK boundary)."""


@dataclass(frozen=True)
class StreamerConfig:
    rate_hz: float = 50.0
    """Setpoint rate; PX4 needs > 2 Hz before and during offboard."""
    yaw_rate_max_deg_s: float = 60.0
    """Most the yaw setpoint turns per second toward the direction of travel."""
    yaw_lookahead_s: float = 0.5
    """How far ahead along the plan the heading looks (control.setpoints.heading)."""
    stats_window: int = 250
    """Sends in the sliding window the rate and interval statistics cover (5 s at 50 Hz)."""

    def __post_init__(self) -> None:
        for key in ("rate_hz", "yaw_rate_max_deg_s"):
            if not getattr(self, key) > 0:
                raise ValueError(f"streamer.{key}: must be > 0, got {getattr(self, key)}")
        if self.yaw_lookahead_s < 0:
            raise ValueError(f"streamer.yaw_lookahead_s: must be >= 0, got {self.yaw_lookahead_s}")
        if self.stats_window < 2:
            raise ValueError(f"streamer.stats_window: must be >= 2, got {self.stats_window}")


@dataclass(frozen=True, eq=False)
class Setpoint:
    """One setpoint as sent."""

    stamp_s: float
    """Clock time it was sampled for (the plan's clock)."""
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    yaw_rad: float
    planner: str
    """The plan it came from (Trajectory.planner)."""


@dataclass(frozen=True)
class StreamStats:
    """The streamer's own measure of its output over the last ``stats_window`` sends."""

    stamp_s: float
    sends: int
    """Setpoints sent since start."""
    missed_ticks: int
    """Deadlines skipped because a tick ran more than one period late (a signal for the watchdog)."""
    send_errors: int
    rate_hz: float
    """Measured send rate over the window; 0 before two sends."""
    interval_p50_ms: float
    interval_p99_ms: float
    interval_max_ms: float


class SetpointSource:
    """The pure core: which plan is flown, and the setpoint (with the rate-limited yaw) it gives at a time."""

    def __init__(self, plan: Trajectory, config: StreamerConfig, yaw_rad: float = 0.0,
                 setpoints: SetpointConfig | None = None) -> None:
        self.config = config
        self.setpoints = setpoints or SetpointConfig()
        """What is fed forward for the vehicle (its drag, a lead): the rollout's ``episode.setpoints``."""
        self._plan, self._withheld = plan, None
        self._pending: tuple[Trajectory, Trajectory | None] | None = None
        self._yaw = float(yaw_rad)
        self._last_t: float | None = None

    def set_plan(self, plan: Trajectory, withheld: Trajectory | None = None) -> None:
        """Fly ``plan`` from the next tick on (a newer call before that tick wins). ``withheld``: a plan the
        planner was refused, looked at while the flown plan stands still (control.setpoints.heading)."""
        if not plan.is_finite():
            raise ValueError(f"plan from {plan.planner or 'unnamed planner'} has non-finite coefficients")
        self._pending = (plan, withheld)

    @property
    def plan(self) -> Trajectory:
        """The newest plan given: the pending one until the next tick takes it up, then the flown one."""
        return self._pending[0] if self._pending else self._plan

    def reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The commanded reference (pos, vel, acc NED) at ``t_s``: start a new plan from it at its own start time
        and the setpoints never jump."""
        return self.plan.state(t_s)

    def tick(self, now_s: float) -> Setpoint:
        """The setpoint for ``now_s``; takes up a pending plan first."""
        if self._pending is not None:
            (self._plan, self._withheld), self._pending = self._pending, None
        pos, vel, acc = (x[0] for x in sample(self._plan, np.array([now_s]), self.setpoints))
        want = heading(self._plan, self._plan.state(now_s)[0], now_s, self.config.yaw_lookahead_s, self._withheld)
        if want is not None:
            # a stall (first tick, or a late one) must not let the yaw jump: at most two periods' worth of turn
            dt = 1.0 / self.config.rate_hz if self._last_t is None else now_s - self._last_t
            dt = min(max(dt, 0.0), 2.0 / self.config.rate_hz)
            step = math.radians(self.config.yaw_rate_max_deg_s) * dt
            err = (want - self._yaw + math.pi) % (2 * math.pi) - math.pi
            self._yaw = (self._yaw + min(max(err, -step), step) + math.pi) % (2 * math.pi) - math.pi
        self._last_t = now_s
        return Setpoint(now_s, pos, vel, acc, self._yaw, self._plan.planner)


class SetpointStreamer:
    """The asyncio task around :class:`SetpointSource`: sends a setpoint every period on absolute deadlines
    (start + k·period, so sleeps never accumulate drift) and measures its own rate and interval jitter.

    ``clock`` gives the plans' time base (an injected stack clock); deadlines run on the event loop's clock.
    """

    def __init__(self, send: Sender, plan: Trajectory, config: StreamerConfig | None = None,
                 clock: Callable[[], float] = time.monotonic, yaw_rad: float = 0.0,
                 setpoints: SetpointConfig | None = None,
                 on_sent: Callable[[Setpoint], None] | None = None) -> None:
        self.config = config or StreamerConfig()
        self.source = SetpointSource(plan, self.config, yaw_rad, setpoints)
        self.on_sent = on_sent
        """Called with every setpoint sent (the flight recorder); it must not block."""
        self._send, self._clock = send, clock
        self._task: asyncio.Task | None = None
        self._sent_at: deque[float] = deque(maxlen=self.config.stats_window)
        self._sends = self._missed = self._errors = 0
        self._sent = asyncio.Event()
        self._first_sent: float | None = None  # loop time of this run's first successful send
        self.last: Setpoint | None = None
        """The last setpoint sent; its ``stamp_s`` tells a watchdog how old the stream is."""
        self.last_error: BaseException | None = None

    def set_plan(self, plan: Trajectory, withheld: Trajectory | None = None) -> None:
        """Replace the flown plan at the next tick (see SetpointSource.set_plan)."""
        self.source.set_plan(plan, withheld)

    def reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The commanded reference (pos, vel, acc NED) at ``t_s``, where a new plan must start."""
        return self.source.reference(t_s)

    def hold_at_reference(self, now_s: float | None = None) -> Trajectory:
        """Replace the plan by a hold at the commanded position (abort): returns that hold plan."""
        now = self._clock() if now_s is None else now_s
        plan = Trajectory.hold(now, self.reference(now)[0])
        self.set_plan(plan)
        return plan

    @property
    def streaming_s(self) -> float:
        """How long this run has been sending (event-loop seconds since its first successful send); 0 before."""
        if self._first_sent is None or not self.running:
            return 0.0
        return asyncio.get_running_loop().time() - self._first_sent

    @property
    def running(self) -> bool:
        return self._task is not None and not self._task.done()

    def start(self) -> None:
        """Start streaming (idempotent). Call from within the running event loop."""
        if not self.running:
            self._first_sent = None
            self._task = asyncio.get_running_loop().create_task(self._run(), name="setpoint-streamer")

    async def close(self) -> None:
        """Stop streaming and wait for the task to end (idempotent). MAVSDK then keeps re-sending the last
        setpoint: leave offboard (hold) before or right after this."""
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def wait_sends(self, n: int, timeout_s: float) -> None:
        """Wait until ``n`` setpoints went out since start (raises asyncio.TimeoutError)."""
        async def _until() -> None:
            while self._sends < n:
                self._sent.clear()
                await self._sent.wait()
        await asyncio.wait_for(_until(), timeout_s)

    def stats(self) -> StreamStats:
        t = np.asarray(self._sent_at)
        iv = np.diff(t) * 1e3
        rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 0.0
        p50, p99, mx = (np.percentile(iv, 50), np.percentile(iv, 99), iv.max()) if len(iv) else (0.0, 0.0, 0.0)
        return StreamStats(self._clock(), self._sends, self._missed, self._errors, float(rate), float(p50),
                           float(p99), float(mx))

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.config.rate_hz
        t0, k = loop.time(), 0
        while True:
            sp = self.source.tick(self._clock())
            self._sent_at.append(loop.time())
            try:
                await self._send(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2, math.degrees(sp.yaw_rad))
                self._sends += 1
                self.last = sp
                self._sent.set()
                if self.on_sent is not None:
                    self.on_sent(sp)
                if self._first_sent is None:
                    self._first_sent = loop.time()
            except Exception as exc:  # a failed send is counted and reported; the stream goes on
                self._errors += 1
                if self.last_error is None or type(exc) is not type(self.last_error):
                    log.warning("setpoint send failed: %s", exc)
                self.last_error = exc
            k += 1
            late = loop.time() - (t0 + k * period)
            if late > period:  # skip the deadlines already past instead of bursting to catch up
                skipped = int(late // period)
                self._missed += skipped
                k += skipped
            await asyncio.sleep(max(0.0, t0 + k * period - loop.time()))
