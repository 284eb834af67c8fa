"""Fault injection for ``flightstack sim --fault NAME@T`` (offline): what breaks, when, and the safe state the
stack must reach — measured, per fault, from the injection to the first moment that state holds.

``T`` is seconds after the application started (its transitions use the same clock; planning starts ~7 s in).
Faults act where the real ones would: the camera's frames, the simulated PX4 (its fault hooks), the planner's
output, the event loop, the process's signals, the RC link.
"""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner.protocol import PlanResult, plan_result
from planner.trajectory import Trajectory


@dataclass(frozen=True)
class FaultSpec:
    name: str
    safe_state: str
    """What the stack must do, in words (the report's column)."""
    bound_s: float
    """How soon after the fault the safe state must hold."""


FAULTS: dict[str, FaultSpec] = {s.name: s for s in (
    FaultSpec("camera-stall", "hold (depth stale)", 0.5),
    FaultSpec("camera-drop", "hold (depth stale)", 0.5),
    FaultSpec("telemetry-stall", "hold (telemetry stale)", 0.3),
    FaultSpec("planner-crash", "the fallback flies from the step that crashed", 0.5),
    FaultSpec("planner-nan", "the gate refuses it; the fallback flies", 0.5),
    FaultSpec("planner-bad", "the gate refuses every plan into an obstacle", 0.5),
    FaultSpec("loop-hang", "PX4 out of the stale offboard stream", 1.5),
    FaultSpec("offboard-reject", "PX4 holds, the application in FAILSAFE", 5.0),
    FaultSpec("geofence-breach", "hold at the fence", 0.5),
    FaultSpec("rc-loss", "the RTG at the card's safe end", 0.5 + 0.6),
    FaultSpec("gps-degrade", "PX4 lands (no 3D fix)", 1.0),
    FaultSpec("sigterm", "PX4 holds, the stream stopped", 1.0),
)}
"""Each fault, its safe state and its bound; where a freshness limit decides, the bound is that limit (camera
0.5 s, telemetry 0.3 s): the watchdog checks at the moment the newest data turns stale, which is no later than
the limit after the fault. A planner fault's bad output never reaches the
stream (``bad_flown`` counts setpoints from it: it must stay 0); its bound is that the fallback is decided within
the plan step that made it (one plan period)."""


@dataclass(frozen=True)
class Fault:
    name: str
    at_s: float

    @property
    def spec(self) -> FaultSpec:
        return FAULTS[self.name]


def parse_fault(text: str) -> Fault:
    """``NAME@T``, e.g. ``camera-stall@15``."""
    name, sep, at = text.partition("@")
    if name not in FAULTS:
        raise ValueError(f"--fault {text!r}: unknown fault {name!r} (known: {', '.join(FAULTS)})")
    try:
        t = float(at) if sep else math.nan
    except ValueError:
        t = math.nan
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"--fault {text!r}: give the time as NAME@T, T seconds after the start (>= 0)")
    return Fault(name, t)


@dataclass
class FaultOutcome:
    fault: Fault
    injected_s: float | None = None
    safe_s: float | None = None
    detail: dict[str, Any] = field(default_factory=dict)

    @property
    def time_to_safe_s(self) -> float | None:
        if self.injected_s is None or self.safe_s is None:
            return None
        return self.safe_s - self.injected_s

    @property
    def held(self) -> bool:
        t = self.time_to_safe_s
        return t is not None and t <= self.fault.spec.bound_s + 1e-9 and not self.detail.get("bad_flown")

    def to_json(self) -> dict[str, Any]:
        t = self.time_to_safe_s
        return {"fault": self.fault.name, "at_s": self.fault.at_s, "safe_state": self.fault.spec.safe_state,
                "bound_s": self.fault.spec.bound_s,
                "injected_s": None if self.injected_s is None else round(self.injected_s, 3),
                "safe_s": None if self.safe_s is None else round(self.safe_s, 3),
                "time_to_safe_s": None if t is None else round(t, 3), "held": self.held, **self.detail}


class FaultyPlanner:
    """Wraps the application's planner; from ``armed()`` on it crashes, returns NaN, or aims at obstacles."""

    def __init__(self, inner: Any, mode: str) -> None:
        self.inner, self.mode = inner, mode
        self.active = False
        self.bad_outputs = 0
        """Plans the wrapper corrupted (or crashes it raised)."""
        self.first_bad_s: float | None = None
        self.clock: Callable[[], float] = time.monotonic

    def __getattr__(self, name: str) -> Any:  # knob, set_rtg, ... as the wrapped planner has them
        return getattr(self.inner, name)

    def reset(self, goal_ned_m: np.ndarray) -> None:
        self.inner.reset(goal_ned_m)

    def plan(self, obs: Any) -> PlanResult:
        if not self.active:
            return self.inner.plan(obs)
        self.bad_outputs += 1
        if self.first_bad_s is None:
            self.first_bad_s = self.clock()
        if self.mode == "planner-crash":
            raise RuntimeError("injected planner crash")
        if self.mode == "planner-nan":
            bad = Trajectory.single(obs.stamp_s, np.full((3, 6), np.nan), 2.0, "nan")
            return plan_result(bad, "faulty")
        return plan_result(_into_obstacle(obs), "faulty")


REACH_S = 1.0
"""A bad plan reaches the obstacle it aims at this soon (inside the gate's checked span)."""


def _into_obstacle(obs: Any) -> Trajectory:
    """A 2 s straight plan from the reference that is inside the nearest mapped obstacle after ``REACH_S`` (or,
    with nothing mapped, 3 m ahead by then): whatever speed that takes."""
    occ = np.argwhere(obs.o_map.any(axis=2)) if obs.o_map.any() else np.zeros((0, 2))
    start = np.asarray(obs.pos_ned_m, dtype=float)
    if len(occ):
        cells = obs.map_origin_ned_m[:2] + (occ + 0.5) * obs.map_res_m
        way = cells[np.argmin(np.linalg.norm(cells - start[:2], axis=1))] - start[:2]
    else:
        way = np.array([3.0, 0.0])
    c = np.zeros((3, 6))
    c[:, 0] = start
    c[:2, 1] = way / REACH_S
    return Trajectory.single(obs.stamp_s, c, 2.0, "into-obstacle")


def hang_loop(seconds: float) -> None:
    """Blocks the calling thread (the event loop, when scheduled on it) while MAVSDK goes on re-sending."""
    time.sleep(seconds)


def send_sigterm() -> None:
    os.kill(os.getpid(), signal.SIGTERM)
