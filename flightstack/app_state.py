"""The flight application's modes, transitions and report (``flightstack.app``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any


class Mode(str, Enum):
    BOOT = "BOOT"
    CONNECTED = "CONNECTED"
    READY = "READY"
    ARMING = "ARMING"
    TAKEOFF = "TAKEOFF"
    PLANNING = "PLANNING"
    HOLD = "HOLD"
    LANDING = "LANDING"
    DONE = "DONE"
    FAILSAFE = "FAILSAFE"


FLYING = (Mode.TAKEOFF, Mode.PLANNING, Mode.HOLD, Mode.LANDING)


@dataclass(frozen=True)
class Transition:
    t_s: float
    """Seconds since the application started."""
    src: str
    dst: str
    cause: str

    def to_json(self) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 3), "from": self.src, "to": self.dst, "cause": self.cause}


@dataclass
class AppReport:
    """What one run of the application did (``flightstack sim`` writes it into summary.json)."""

    outcome: str = "stopped"
    """'goal' (reached and, if asked, landed), 'aborted', 'time_limit', 'failsafe', 'refused', 'stopped', 'error'."""
    transitions: list[Transition] = field(default_factory=list)
    plan_ms: list[float] = field(default_factory=list)
    recordings: list[dict] = field(default_factory=list)
    """What each recorder wrote (path, messages, dropped, bytes, error)."""
    recorder_errors: list[str] = field(default_factory=list)
    gated_steps: int = 0
    fallback_steps: int = 0
    stream: dict[str, float] = field(default_factory=dict)
    rtg: list[tuple[float, float, str]] = field(default_factory=list)
    """(t_s, rtg, why) each time the planner's RTG changed."""
    error: str | None = None
    planning_s: tuple[float, float] | None = None
    """(start, end) of the planning phase, seconds since the application started."""
    watchdog: dict[str, int] = field(default_factory=dict)
    """Watchdog interventions per input (depth, telemetry, plan, setpoint) while flying offboard."""
    loop_guard_trips: int = 0
    """Times the loop guard found the event loop hung in offboard and stopped offboard from its thread."""
    fence_refusals: int = 0
    """Plan steps whose plan the gate passed and the geofence refused (also in ``gated_steps``)."""
    fence_breaches: int = 0
    prearm_refusals: int = 0
    """Starts refused before arming (the model, or a goal outside the geofence)."""
    planner_errors: int = 0
    """Plan steps whose planner raised (the fallback flew)."""
    camera_errors: int = 0
    """Frame reads that raised (a camera gone)."""
    fallback_at_s: list[float] = field(default_factory=list)
    """When each plan step that left the fallback flying was decided (seconds since the start)."""
    heap_frozen: int = 0
    """Objects start-up left that the cyclic collector no longer scans (core.heap.freeze_start_up)."""
    gps_losses: int = 0
    """Times the GPS fix was lost while flying offboard (the flight then lands)."""
