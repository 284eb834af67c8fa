"""One flight of the application's mission: arm, take off, plan to the goal in offboard, hold, land (mixed into
``flightstack.app.FlightApp``, whose state machine and stages it drives)."""

from __future__ import annotations

import asyncio
import contextlib
import math

import numpy as np

from control.link import CommandRefused, LinkError
from control.streamer import SetpointStreamer
from flightstack.app_state import Mode
from planner.trajectory import Trajectory


class FlightMixin:
    """The flight phases of :class:`flightstack.app.FlightApp` (its state lives there)."""

    async def _fly(self) -> str:
        """One mission: arm, take off, plan to the goal in offboard, hold, land. Returns the outcome."""
        cfg, link = self.cfg, self.link
        self._abort = self._land = False
        self._end, self._stream_cut = None, False
        self._to(Mode.ARMING, "start")
        refusal = self._prearm_refusal()
        if refusal is not None:
            self.report.prearm_refusals += 1
            self._to(Mode.FAILSAFE, f"pre-arm: {refusal}")
            await self._say("error", f"arming refused: {refusal}")
            return "refused"
        try:
            await link.arm()
        except CommandRefused as exc:
            self._to(Mode.FAILSAFE, f"arming refused: {exc.reason or exc.result}")
            await self._say("error", f"arming refused: {exc.reason or exc.result}")
            return "refused"
        await link.wait_for(lambda s: s.armed, 5.0, "PX4 to report armed")
        self._to(Mode.TAKEOFF, f"armed; climbing to {cfg.mission.takeoff_alt_m} m")
        try:
            await link.takeoff(cfg.mission.takeoff_alt_m)
        except CommandRefused as exc:
            self._to(Mode.FAILSAFE, f"takeoff refused: {exc.reason or exc.result}")
            with contextlib.suppress(LinkError):
                await link.disarm()
            return "refused"
        home_d = float(np.nan_to_num(link.snapshot().home_ned_m[2]))
        want = home_d - cfg.mission.takeoff_alt_m
        await link.wait_for(lambda s: s.pos_ned_m[2] < want + 0.15 and s.landed_state == "IN_AIR", 60.0,
                            f"the climb to {cfg.mission.takeoff_alt_m} m")
        outcome = await self._plan_to_goal()
        if self._end is not None:
            return await self._end_flight()
        if outcome != "failsafe":
            outcome = await self._hold_then_land(outcome) or outcome
        return outcome

    async def _plan_to_goal(self) -> str:
        cfg, link = self.cfg, self.link
        s = link.snapshot()
        now = self.clock()
        hold = Trajectory.hold(now, s.pos_ned_m)
        self.streamer = SetpointStreamer(self._send_setpoint, hold, cfg.streamer, clock=self.clock,
                                         yaw_rad=s.yaw_rad if math.isfinite(s.yaw_rad) else 0.0,
                                         setpoints=cfg.setpoints,
                                         on_sent=(lambda sp: self.flog.setpoint(self.clock(), sp))
                                         if self.flog.active else None)
        self.guard.arm()  # from the first setpoint on, MAVSDK may re-send it by itself
        try:
            await link.start_offboard(self.streamer, warmup_s=1.0, timeout_s=5.0)
        except LinkError as exc:
            self._to(Mode.FAILSAFE, f"offboard refused: {getattr(exc, 'reason', None) or exc}")
            await self._leave_offboard()
            return "failsafe"
        self._planner.reset(self.goal_ned)
        self._to(Mode.PLANNING, "offboard; planning to the goal")
        start = self.now_s()
        self.report.planning_s = (start, start)
        self.watchdog.watch(["setpoint", "plan"], self.clock())
        self._acting_on = frozenset(self.watchdog.watched)
        self._planning = True
        planner_task = self._spawn(self._plan_loop(), "planner")
        try:
            outcome = await self._watch_planning(start)
        finally:
            self._planning = False
            self._held.clear()
            self.watchdog.unwatch(["plan"])
            self._acting_on = frozenset({"telemetry", "setpoint"})  # holding still: the map and plans rest
            planner_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await planner_task
            self.report.planning_s = (start, self.now_s())
        return outcome

    async def _watch_planning(self, start_s: float) -> str:
        """The watchdog of the planning phase: goal, time limit, operator, PX4 leaving offboard, stale telemetry."""
        cfg, link = self.cfg, self.link
        while True:
            await asyncio.sleep(0.05)
            if self._end is not None:  # the watchdog or the fence ends the flight (_fly does it)
                return "failsafe"
            s = link.snapshot()
            age = s.age_s("pos_stamp_s", self.clock())
            if age > cfg.link.telemetry_timeout_s:
                self._to(Mode.FAILSAFE, f"position telemetry {age:.1f} s old")
                await self._leave_offboard()
                return "failsafe"
            if s.flight_mode != "OFFBOARD":
                self._to(Mode.FAILSAFE, f"PX4 left offboard: {s.flight_mode} ({s.status_text or 'no reason'})")
                await self._close_streamer()
                return "failsafe"
            if self._abort:
                self._to(Mode.HOLD, "operator: abort")
                return "aborted"
            if self._land:
                return "aborted"
            d = float(np.linalg.norm((s.pos_ned_m - self.goal_ned)[:2]))
            if d < cfg.mission.goal_tolerance_m:
                self._to(Mode.HOLD, f"goal reached ({d:.2f} m)")
                return "goal"
            if self.now_s() - start_s > cfg.mission.time_limit_s:
                self._to(Mode.HOLD, f"time limit {cfg.mission.time_limit_s:g} s")
                return "time_limit"

    async def _hold_then_land(self, outcome: str) -> str | None:
        """Hold in offboard at the commanded position, then (if asked) land. Returns 'failsafe' where a safety
        check ended the hold, else None."""
        cfg = self.cfg
        if self.streamer is not None:
            self.streamer.hold_at_reference()
        if self.mode is not Mode.HOLD:
            self._to(Mode.HOLD, "operator: land" if self._land else outcome)
        wait_s = cfg.mission.hold_s
        if outcome == "aborted" and not self._land:
            wait_s = math.inf  # an abort holds until the operator lands (or stops) it
        t_end = self.clock() + wait_s
        while self.clock() < t_end and not self._land:
            await asyncio.sleep(0.05)
            if self._end is not None:
                return await self._end_flight()
            if self.link.snapshot().flight_mode != "OFFBOARD":
                self._to(Mode.FAILSAFE, f"PX4 left offboard in hold: {self.link.snapshot().flight_mode}")
                await self._close_streamer()
                return None
        if not (cfg.mission.land_at_goal or self._land):
            return None
        await self._leave_offboard()
        self._to(Mode.LANDING, "operator: land" if self._land else f"{outcome}: landing")
        await self.link.land()
        await self.link.wait_for(lambda s: s.landed_state == "ON_GROUND" or not s.armed, 120.0, "the landing")
        self._to(Mode.DONE, "landed")
        return None
