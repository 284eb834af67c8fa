"""The flight application's safety supervision: the pre-arm check, the watchdog loop, the geofence, the end of a
flight a safety check asks for, and the loop guard's action (mixed into ``flightstack.app.FlightApp``)."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import time
from typing import Any

import numpy as np

from control.link import OFFBOARD, FixType, LinkError
from flightstack.app_state import Mode
from flightstack.onboard_config import repo_path
from safety.geofence import Geofence, GeofenceConfig
from safety.model_check import check_model
from safety.watchdog import Verdict, worst

log = logging.getLogger("flightstack")

DEADLINE_SLACK_S = 0.001
"""A check scheduled for an input's staleness runs this long after the limit (the limit itself is still fresh)."""


class SafetyMixin:
    """What :class:`flightstack.app.FlightApp` does to keep the vehicle safe (its state lives there)."""

    def set_geofence(self, cfg: GeofenceConfig, home_ned_m: np.ndarray | None = None) -> None:
        """Fence the flight with ``cfg`` about ``home_ned_m`` (PX4's local NED of home; None: the current home)."""
        home = self.fence.home_ned_m if home_ned_m is None else home_ned_m
        self.fence = Geofence(cfg, home)
        self.checked.fence = self.fence
        self.flog.geofence(self.clock(), self.fence.home_ned_m, dataclasses.asdict(cfg))

    def _prearm_refusal(self) -> str | None:
        """Why the vehicle must not arm for this start (short: a status text), or None."""
        cfg = self.cfg
        if cfg.planner.planner == "dt":
            why = check_model(repo_path(cfg.planner.model), cfg.observation, cfg.planner.rate_hz,
                              self._model_hashes)
            if why is not None:
                return why
        if self.goal_ned is not None and not self.fence.contains(self.goal_ned, self.fence.cfg.margin_m)[0]:
            return f"goal outside geofence ({self.fence.cfg.describe()})"
        return None

    @property
    def _offboard(self) -> bool:
        """Flying offboard on our stream (the watchdog and the fence act only then)."""
        return (self.mode in (Mode.PLANNING, Mode.HOLD) and self.streamer is not None and self.streamer.running
                and self.link.snapshot().flight_mode == "OFFBOARD")

    async def _watchdog_loop(self) -> None:
        """At ``watchdog.rate_hz``: beat the loop guard, check every watched input and the fence, ping systemd."""
        period = 1.0 / self.cfg.watchdog.rate_hz
        while True:
            self.guard.beat()
            now = self.clock()
            s = self.link.snapshot()
            self.watchdog.beat("telemetry", s.pos_stamp_s)
            if self.streamer is not None and self.streamer.last is not None:
                self.watchdog.beat("setpoint", self.streamer.last.stamp_s)
            verdicts = self.watchdog.check(now)
            if self._offboard and self._end is None:
                self._on_verdicts([v for v in verdicts if v.name in self._acting_on])
                self._check_fence(s)
                if s.fix is FixType.NONE and math.isfinite(s.gps_stamp_s):  # no position source: land now
                    self.report.gps_losses += 1
                    self._request_end("land", "GPS fix lost")
            if self.watchdog.fresh(now):  # systemd restarts a service whose inputs stay stale (WatchdogSec)
                self.notifier.watchdog(time.monotonic())
            # the next check at the period or just after the soonest input would turn stale, whichever is first
            wake = min(period, self.watchdog.next_stale_s() + DEADLINE_SLACK_S - self.clock())
            await asyncio.sleep(max(wake, DEADLINE_SLACK_S))

    def _on_verdicts(self, verdicts: list[Verdict]) -> None:
        for v in verdicts:
            if v.new:
                self.flog.watchdog(self.clock(), v)
                self.report.watchdog[v.name] = self.report.watchdog.get(v.name, 0) + 1
                log.warning("%s: %s", v.cause, v.action)
        w = worst(verdicts)
        if w is None:
            if self._held and self._planning:
                names, self._held = ", ".join(sorted(self._held)), set()
                self._to(Mode.PLANNING, f"watchdog: {names} fresh again")
            return
        if w.action == "hold":
            stale = {v.name for v in verdicts}
            if self._planning and not self._held:
                self.streamer.hold_at_reference()
                self._to(Mode.HOLD, w.cause)
                self._spawn(self._say("warning", w.cause), "watchdog-text", keep=False)
            if self._planning:
                self._held = stale
            return
        self._request_end("land" if w.action == "land" else "hold", w.cause)

    def _check_fence(self, s: Any) -> None:
        if not math.isfinite(s.pos_stamp_s):
            return
        out = float(self.fence.outside_m(s.pos_ned_m)[0])
        if out > 0.0:
            self.report.fence_breaches += 1
            self._request_end(self.fence.cfg.action, f"geofence breach: {out:.1f} m outside")

    def _request_end(self, action: str, cause: str) -> None:
        """End the flight (the mission does it at its next tick): brake in offboard now, then leave offboard and
        hand the vehicle to PX4's ``action`` (hold, land, rtl)."""
        if self._end is not None:
            return
        log.error("%s: ending the flight (PX4 %s)", cause, action)
        self._end = (action, cause)
        if self.streamer is not None:
            self.streamer.hold_at_reference()

    async def _end_flight(self) -> str:
        """The flight a safety check ended: FAILSAFE, PX4's Hold (leaving offboard), then its Land or Return."""
        action, cause = self._end
        verb = {"hold": "holds", "land": "lands", "rtl": "returns"}[action]
        self._to(Mode.FAILSAFE, f"{cause}; PX4 {verb}")
        await self._leave_offboard()
        try:
            if action == "land":
                await self.link.land()
            elif action == "rtl":
                await self.link.action.return_to_launch()
        except Exception as exc:  # PX4 refusing leaves it in Hold, which is safe; say so
            log.error("PX4 refused %s after %s: %s; it holds", action, cause, exc)
            await self._say("error", f"{action} refused: PX4 holds")
        return "failsafe"

    async def _send_setpoint(self, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray,
                             yaw_deg: float) -> None:
        if self._stream_cut:
            raise LinkError("the loop guard stopped offboard: no more setpoints this flight")
        await self.link.send_setpoint(pos_ned_m, vel_ned_m_s, acc_ned_m_s2, yaw_deg)

    def _guard_make_safe(self, cause: str) -> None:
        """The loop guard's action, on its own thread while the event loop hangs. MAVSDK's blocking offboard
        ``stop()`` (the C library under ``OffboardAsync``, which releases the GIL) first ends MAVSDK's re-sending
        of the last setpoint, then switches PX4 to Hold (DO_SET_MODE) and waits for the ack: it works on any
        transport MAVSDK holds (serial on the Jetson), where a second MAVLink socket would not. Should the ack
        not come, the stream is still gone and PX4's offboard-loss failsafe (COM_OF_LOSS_T) takes over."""
        self._stream_cut = True
        self.report.loop_guard_trips += 1
        # the blocking plugins under MAVSDK's asyncio wrappers (control/link.py has no public handle on them)
        offboard = getattr(self.link.offboard, "_plugin", None)
        telemetry = getattr(self.link.telemetry, "_plugin", None)
        if offboard is None:
            raise LinkError("loop guard: no MAVSDK offboard plugin to stop")
        mode = getattr(telemetry.flight_mode(), "name", "UNKNOWN") if telemetry is not None else "UNKNOWN"
        if mode not in (OFFBOARD, "UNKNOWN"):  # the pilot or PX4 took over: their mode stands
            log.critical("loop guard: %s; PX4 already in %s, stream cut", cause, mode)
            return
        self.notifier.status(f"loop guard: {cause}; PX4 Hold")
        offboard.stop()
        log.critical("loop guard: MAVSDK offboard stopped, PX4 to Hold")
