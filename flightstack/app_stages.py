"""The flight application's stages (``flightstack.app``): telemetry poses into the map, camera frames into the map
on the map thread, and the planner at ``planner.rate_hz``: observation, plan on the planner thread, the gate and
the fallback (:func:`safety.decision.decide`), then the streamer."""

from __future__ import annotations

import asyncio
import logging
import math
import time

import numpy as np

from flightstack.flight_log import step_message
from flightstack.stages import level_pose
from planner.observation import build_observation
from planner.protocol import PlanResult
from safety.decision import decide

log = logging.getLogger("flightstack")


class StagesMixin:
    """The stage tasks of :class:`flightstack.app.FlightApp` (its state lives there)."""

    async def _pose_feed(self) -> None:
        """Telemetry poses into the map's pose history (frames are placed by their stamp)."""
        last = math.nan
        while True:
            s = self.link.snapshot()
            if s.pos_stamp_s != last and math.isfinite(s.yaw_rad):
                last = s.pos_stamp_s
                self.flog.state(self.clock(), s)
                if self.map is not None:
                    self.map.push_pose(level_pose(s.pos_stamp_s, s.pos_ned_m, s.yaw_rad))
            await asyncio.sleep(0.01)

    async def _map_loop(self) -> None:
        """Frames into the map, on the map thread, at most ``camera.rate_hz``."""
        loop = asyncio.get_running_loop()
        period = 1.0 / self.cfg.camera.rate_hz
        next_t = self.clock()
        while True:
            try:
                frame = await loop.run_in_executor(self._map_exec, self.frames.read)
            except Exception as exc:  # the camera gone: the depth goes stale and the watchdog acts; keep trying
                self.report.camera_errors += 1
                if self.report.camera_errors == 1 or self.report.camera_errors % 50 == 0:
                    log.error("camera: %s: %s", type(exc).__name__, exc)
                await asyncio.sleep(0.1)
                continue
            if frame is None or frame.stamp_s < next_t:
                continue
            next_t = frame.stamp_s + period * 0.9
            await loop.run_in_executor(self._map_exec, self.map.integrate, frame)
            self.watchdog.beat("depth", frame.stamp_s)  # the map is as fresh as the frame's capture

    async def _plan_loop(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.cfg.planner.rate_hz
        t_next = loop.time()
        while True:
            await self._plan_step(loop)
            t_next += period
            late = loop.time() - t_next
            if late > 0:  # a step that overran: start the next now, on the new beat
                t_next = loop.time()
            await asyncio.sleep(max(0.0, t_next - loop.time()))

    async def _plan_step(self, loop: asyncio.AbstractEventLoop) -> None:
        cfg, s, streamer = self.cfg, self.link.snapshot(), self.streamer
        now = self.clock()
        t0 = time.perf_counter()
        ref_pos, ref_vel, ref_acc = streamer.reference(now)
        stray = float(np.linalg.norm(ref_pos - s.pos_ned_m))
        if stray > cfg.mission.stray_limit_m:  # re-anchor: plan from where the vehicle is
            ref_pos, ref_vel, ref_acc = s.pos_ned_m, s.vel_ned_m_s, np.nan_to_num(s.acc_ned_m_s2)
        self._apply_rtg(now)
        frames = 0
        if self.map is not None:
            win = await loop.run_in_executor(self._map_exec, self.map.window, now, s.pos_ned_m)
            o_map, origin, known, struck, frames = win.o_map, win.origin_ned_m, win.o_known, win.o_struck, win.frames
        else:  # no camera: nothing is known to be in the way, nor known to be free
            shape = tuple(cfg.observation.shape)
            o_map = np.zeros(shape, np.uint8)
            from planner.observation import window_origin

            origin, known, struck = window_origin(s.pos_ned_m, shape, cfg.observation.res_m), None, None
        obs = build_observation(now, o_map, origin, ref_pos, ref_vel, ref_acc, self.goal_ned, cfg.observation,
                                s.yaw_rad, known, struck)
        try:
            result = await loop.run_in_executor(self._plan_exec, self._planner.plan, obs)
        except Exception as exc:  # a planner that crashes leaves the fallback flying from this very step
            self.report.planner_errors += 1
            log.error("planner failed: %s: %s", type(exc).__name__, exc)
            result = PlanResult(None, getattr(self._planner, "name", "planner"), reasons=("planner_error",))
        current = streamer.source.plan
        d = decide(result, obs, self.checked, current, cfg.fallback)
        self.report.plan_ms.append((time.perf_counter() - t0) * 1e3)
        if self.flog.active:
            self._steps += 1
            held = bool(self._held or self._end is not None)
            self.flog.step(now, step_message(now, self._steps, frames, s.pos_ned_m, s.yaw_rad,
                                             (ref_pos, ref_vel, ref_acc), self.goal_ned, self._rtg_now(), held,
                                             current, result, d, self.report.plan_ms[-1]))
            self.flog.map_window(now, o_map, origin, cfg.observation.res_m)
        self.watchdog.beat("plan", now)  # the step is done: what flies was decided (a refusal is the fallback's)
        if d.new is None:
            self.report.fallback_steps += 1
            self.report.fallback_at_s.append(round(self.now_s(), 4))
            self.report.gated_steps += int(d.gated)
            if d.gated and d.reason == "geofence":
                self.report.fence_refusals += 1
                log.warning("plan refused: it leaves the geofence (%s)", self.fence.cfg.describe())
        if self._held or self._end is not None:  # held by the watchdog: plans are made and judged, not flown
            return
        if d.flown is not streamer.source.plan:
            streamer.set_plan(d.flown, d.withheld if d.reason == "unseen" else None)
