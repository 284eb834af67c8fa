"""The watchdog: is every input of the flight still fresh, and what to do when one is not — plus the loop guard,
a thread outside the event loop that makes the vehicle safe when the loop itself stops.

:class:`Watchdog` is the pure core: inputs ``beat(name, stamp_s)`` when fresh data comes, ``check(now_s)`` says
which are stale and the action configured for each. An input that went stale counts as stale until it has been
fresh again for ``recover_s`` (hysteresis: a flickering camera does not toggle hold and planning at 6 Hz).

:class:`LoopGuard` exists because of MAVSDK's offboard plugin (control/streamer.py): it re-sends the last setpoint
by itself at about 20 Hz, so when the application's event loop hangs, PX4 keeps receiving a fresh-looking stale
setpoint and its own offboard-loss failsafe never fires. Nothing on the hung loop can help, so the guard is a
daemon thread that the loop beats; when the beat stops for ``loop_timeout_s`` it calls ``make_safe`` from its own
thread (the application stops MAVSDK's offboard through MAVSDK's blocking API: see flightstack/app.py).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

ACTIONS = ("hold", "land", "failsafe")
"""hold: hold at the commanded position in offboard until the input is fresh again; land: PX4 Land; failsafe:
the mission's FAILSAFE and PX4's Hold."""
INPUTS = ("depth", "telemetry", "plan", "setpoint")
SEVERITY = {"hold": 0, "land": 1, "failsafe": 2}


@dataclass(frozen=True)
class InputLimit:
    max_age_s: float = field(default=0.5, metadata={"min": 0.01, "max": 30.0})
    """The input is stale once its newest data is older than this."""
    action: str = field(default="hold", metadata={"choices": ACTIONS})


@dataclass(frozen=True)
class WatchdogConfig:
    depth: InputLimit = field(default_factory=lambda: InputLimit(0.5, "hold"))
    """Depth frames fused into the map (watched only where a camera is configured), by their capture stamp."""
    telemetry: InputLimit = field(default_factory=lambda: InputLimit(0.25, "hold"))
    """Position telemetry (LOCAL_POSITION_NED, ~30 Hz from PX4), by its arrival. Hold rides out a short gap on
    PX4's own estimate; ``link.telemetry_timeout_s`` (1 s) ends the flight in FAILSAFE if it lasts. 0.25 s, not
    the 0.3 s the stack must hold within: a sample can arrive a few ms after the vehicle stopped sending, and the
    check then runs a few ms late on the event loop (D62)."""
    plan: InputLimit = field(default_factory=lambda: InputLimit(1.5, "hold"))
    """The planner's last completed step (its plan or the fallback decided to fly), 2 Hz: a planner that hangs
    or overruns. Not the last plan the gate accepted: refusals are normal at the start of every flight (the map
    is still empty) and the fallback already brakes through them; holding then changed nothing but the mode."""
    setpoint: InputLimit = field(default_factory=lambda: InputLimit(0.1, "failsafe"))
    """The setpoint stream's last send (50 Hz). Its action cannot be hold: holding needs that very stream."""
    recover_s: float = field(default=1.0, metadata={"min": 0.0, "max": 60.0})
    """A stale input counts as fresh again only after it has been fresh this long."""
    rate_hz: float = field(default=20.0, metadata={"min": 20.0, "max": 200.0})
    """How often the application checks (and beats the loop guard)."""
    loop_timeout_s: float = field(default=0.5, metadata={"min": 0.1, "max": 5.0})
    """The event loop silent this long while in offboard: the loop guard stops offboard from its own thread."""

    def __post_init__(self) -> None:
        if self.setpoint.action == "hold":
            raise ValueError("watchdog.setpoint.action: hold needs the stream that is stale; use failsafe "
                             "(PX4 Hold) or land")
        if self.loop_timeout_s <= 1.0 / self.rate_hz:
            raise ValueError(f"watchdog.loop_timeout_s: must be longer than one beat (1 / rate_hz = "
                             f"{1.0 / self.rate_hz:.3f} s), got {self.loop_timeout_s}")

    def limit(self, name: str) -> InputLimit:
        if name not in INPUTS:
            raise KeyError(f"watchdog: unknown input {name!r} (known: {', '.join(INPUTS)})")
        return getattr(self, name)


@dataclass(frozen=True)
class Verdict:
    """One stale input at a check."""

    stamp_s: float
    """The check's time."""
    name: str
    age_s: float
    """Age of the input's newest data (inf: never came)."""
    max_age_s: float
    action: str
    new: bool
    """This check is the first to find it stale (an intervention: act on it)."""

    @property
    def cause(self) -> str:
        age = "never came" if math.isinf(self.age_s) else f"{self.age_s:.2f} s old"
        return f"watchdog: {self.name} {age} (limit {self.max_age_s:g} s)"


def worst(verdicts: Iterable[Verdict]) -> Verdict | None:
    """The verdict with the most severe action (failsafe > land > hold), or None."""
    return max(verdicts, key=lambda v: SEVERITY[v.action], default=None)


class Watchdog:
    """Freshness of the watched inputs (pure, no clock of its own: every call gives the time)."""

    def __init__(self, cfg: WatchdogConfig | None = None) -> None:
        self.cfg = cfg or WatchdogConfig()
        self._last: dict[str, float] = {}
        self._stale: set[str] = set()
        self._fresh_since: dict[str, float] = {}
        self.interventions: dict[str, int] = {}
        """Times each input went stale."""

    @property
    def watched(self) -> tuple[str, ...]:
        return tuple(self._last)

    def watch(self, names: Iterable[str], now_s: float) -> None:
        """Start watching ``names``; each counts as fresh at ``now_s`` (its grace until the first data)."""
        for name in names:
            self.cfg.limit(name)
            if name not in self._last:
                self._last[name] = now_s

    def unwatch(self, names: Iterable[str] | None = None) -> None:
        """Stop watching ``names`` (None: all); their stale state is forgotten, their counts are not."""
        for name in list(self._last) if names is None else names:
            self._last.pop(name, None)
            self._stale.discard(name)
            self._fresh_since.pop(name, None)

    def beat(self, name: str, stamp_s: float) -> None:
        """Fresh data of ``name`` stamped ``stamp_s`` (a stamp older than the newest is ignored; NaN too)."""
        if name in self._last and stamp_s > self._last[name]:
            self._last[name] = stamp_s

    def age_s(self, name: str, now_s: float) -> float:
        return now_s - self._last[name] if name in self._last else math.inf

    def fresh(self, now_s: float) -> bool:
        """Every watched input within its age limit now (no hysteresis: what systemd's WATCHDOG=1 follows)."""
        return all(self.age_s(name, now_s) <= self.cfg.limit(name).max_age_s for name in self._last)

    def next_stale_s(self) -> float:
        """The soonest time a watched input that is fresh now turns stale if no data comes (inf: none watched).
        The application checks then, so a stale input is found at its limit, not up to one check period late."""
        return min((t + self.cfg.limit(n).max_age_s for n, t in self._last.items() if n not in self._stale),
                   default=math.inf)

    def check(self, now_s: float) -> list[Verdict]:
        """The watched inputs that are stale at ``now_s`` (with hysteresis), most severe first."""
        out = []
        for name in self._last:
            lim = self.cfg.limit(name)
            age = self.age_s(name, now_s)
            new = False
            if age > lim.max_age_s:
                self._fresh_since.pop(name, None)
                if name not in self._stale:
                    self._stale.add(name)
                    self.interventions[name] = self.interventions.get(name, 0) + 1
                    new = True
            elif name in self._stale:
                since = self._fresh_since.setdefault(name, now_s)
                if now_s - since >= self.cfg.recover_s:
                    self._stale.discard(name)
                    del self._fresh_since[name]
            if name in self._stale:
                out.append(Verdict(now_s, name, age, lim.max_age_s, lim.action, new))
        return sorted(out, key=lambda v: -SEVERITY[v.action])


class LoopGuard:
    """A daemon thread that calls ``make_safe(cause)`` once when :meth:`beat` has not been called for
    ``timeout_s`` while armed. ``arm()`` when a stale loop would be dangerous (offboard), ``disarm()`` after.

    After a trip it stays disarmed until armed again: the vehicle is out of offboard and the application, if it
    ever runs again, finds PX4 out of offboard and ends the flight in FAILSAFE itself."""

    def __init__(self, timeout_s: float, make_safe: Callable[[str], None],
                 clock: Callable[[], float] = time.monotonic, poll_s: float = 0.02) -> None:
        self.timeout_s, self.make_safe, self.clock, self.poll_s = timeout_s, make_safe, clock, poll_s
        self._beat = clock()
        self._armed = False
        self._quit = threading.Event()
        self._thread: threading.Thread | None = None
        self.trips: list[tuple[float, float]] = []
        """(clock time, seconds the loop had been silent) of every trip."""
        self.error: BaseException | None = None
        """What ``make_safe`` raised at the last trip, if anything."""

    def beat(self) -> None:
        """The loop is alive (a float store: safe from any thread)."""
        self._beat = self.clock()

    def arm(self) -> None:
        self._beat = self.clock()
        self._armed = True

    def disarm(self) -> None:
        self._armed = False

    @property
    def armed(self) -> bool:
        return self._armed

    def start(self) -> LoopGuard:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="loop-guard", daemon=True)
            self._thread.start()
        return self

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (idempotent); a ``make_safe`` under way is waited for up to ``timeout_s``."""
        self._quit.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def _run(self) -> None:
        while not self._quit.wait(self.poll_s):
            silent = self.clock() - self._beat
            if not self._armed or silent <= self.timeout_s:
                continue
            self._armed = False
            self.trips.append((self.clock(), silent))
            cause = f"event loop silent {silent:.2f} s (limit {self.timeout_s:g} s)"
            log.critical("loop guard: %s; making the vehicle safe from its own thread", cause)
            try:
                self.make_safe(cause)
            except Exception as exc:  # the guard thread must outlive what it calls
                self.error = exc
                log.critical("loop guard: making safe failed: %r", exc)
