"""``flightstack sim``: the onboard application, unchanged, flying a simulated world through PX4 over MAVLink
(offline: it imports ``sim`` inside its functions).

The vehicle is the simulated PX4 (:class:`sim.vehicle.SimPX4`, started here in a process of its own on free loopback
ports, as PX4 SITL runs beside the companion) or an external
one (``--vehicle URL``: ``flightstack vehicle`` in another process, a PX4 SITL, hardware). The world is placed so
that its start is where the vehicle is once it has taken off (fixed when PX4 first reports ready); the simulated
D455 renders it at the pose the vehicle reports, and the application is handed the world's goal in PX4's local
frame. Collisions and the figures are judged on the simulated PX4's true position (on an external vehicle: on
what it reports). Runs in real time.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.app import AppReport, FlightApp, Mode, Transition
from flightstack.onboard_config import OnboardConfig
from perception.frames import CameraMount
from perception.types import DepthFrame, Pose

# The simulator is imported inside the functions: flightstack/ is onboard code and never imports sim at load.
World = Any


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SimFrames:
    """The simulated D455 as the application's frame source: every ``1 / rate_hz`` s it renders the world at the
    pose the vehicle last reported, shifted into the world's frame by ``offset`` (set once the world is placed;
    until then no frames)."""

    def __init__(self, camera: Any, rate_hz: float, pose_now: Callable[[], Pose | None]) -> None:
        self.camera = camera
        """A ``sim.camera.SimDepthCamera`` of the world."""
        self.rate_hz, self.pose_now = rate_hz, pose_now
        self.offset: np.ndarray | None = None
        self._next = time.monotonic()
        self._closed = threading.Event()

    stalled = False
    """Fault camera-stall: no frames come (reads wait and give nothing)."""
    dropped = False
    """Fault camera-drop: the camera is gone (reads raise)."""

    def read(self) -> DepthFrame | None:
        if self.dropped:
            self._closed.wait(0.05)
            raise RuntimeError("simulated D455 disconnected (fault camera-drop)")
        if self.stalled:
            self._closed.wait(1.0 / self.rate_hz)
            return None
        self._next += 1.0 / self.rate_hz
        wait = self._next - time.monotonic()
        if wait < 0:
            self._next = time.monotonic()  # late (the renderer is slower than the rate): no burst to catch up
        elif self._closed.wait(wait):
            return None
        if self.stalled or self.dropped:  # the fault came while waiting for the frame's time: no frame after it
            return None
        pose = self.pose_now()
        if pose is None or self.offset is None:
            return None
        seen_from = Pose(pose.stamp_s, np.asarray(pose.pos_ned_m, float) + self.offset, pose.q_ned_frd)
        frame = self.camera.render(seen_from)
        return dataclasses.replace(frame, stamp_s=pose.stamp_s)  # on the application's clock, at its pose

    def close(self) -> None:
        self._closed.set()


@dataclass
class Monitor:
    """The flight as the simulator judges it: the vehicle's position in the world's frame at ~20 Hz."""

    t: list[float] = field(default_factory=list)
    pos: list[list[float]] = field(default_factory=list)
    collision: dict[str, Any] | None = None


@dataclass(frozen=True)
class MavlinkFlightResult:
    summary: dict[str, Any]
    report: AppReport
    monitor: Monitor


def fly_over_mavlink(world: World, cfg: OnboardConfig, dyn_cfg: Any, cam: Any,
                     mount: CameraMount, vehicle_radius_m: float, vehicle_url: str | None = None,
                     seed: int = 0, progress: bool = True, planner: Any = None,
                     faults: tuple = (), recorders: tuple = (),
                     rtg_switch: tuple[float, float] | None = None) -> MavlinkFlightResult:
    """Fly ``world`` with the application over MAVLink; the simulated PX4 (``vehicle_url`` None) is started and
    stopped here. ``faults``: :class:`flightstack.sim_faults.Fault` to inject (the simulated PX4's need it).
    ``rtg_switch`` (T, R): a ground station sets FS_RTG to R T s after planning starts."""
    px4 = None
    names = {f.name for f in faults}
    if vehicle_url is None:
        from sim.vehicle_process import SimPX4Process

        api, gcs = free_udp_port(), free_udp_port()
        extra = {"gps_fix_type": 6} if "gps-degrade" in names else {}  # RTK fixed, to degrade from
        px4 = SimPX4Process(dyn_cfg, api_port=api, gcs_port=gcs, seed=seed,
                            yaw_rad=float(np.arctan2(*(world.goal - world.start)[1::-1])), **extra)
        px4.gcs_port = gcs
        cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, url=f"udpin://127.0.0.1:{api}"))
        px4.start()
    else:
        cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, url=vehicle_url))
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, autostart=True, exit_when_done=True))
    if "rc-loss" in names:
        cfg = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, rtg_source="rc"))
    try:
        return asyncio.run(_fly(world, cfg, cam, mount, vehicle_radius_m, px4, seed, progress, planner, faults,
                                recorders, rtg_switch))
    finally:
        if px4 is not None:
            px4.stop()


async def _fly(world: World, cfg: OnboardConfig, cam: Any, mount: CameraMount, radius_m: float,
               px4: Any, seed: int, progress: bool, planner: Any, faults: tuple = (),
               recorders: tuple = (), rtg_switch: tuple[float, float] | None = None) -> MavlinkFlightResult:
    from sim.camera import SimDepthCamera

    wall0 = time.perf_counter()
    app: FlightApp

    def reported_pose() -> Pose | None:
        s = app.link.snapshot()
        if not (math.isfinite(s.pos_stamp_s) and math.isfinite(s.yaw_rad)):
            return None
        from flightstack.stages import level_pose

        return level_pose(s.pos_stamp_s, s.pos_ned_m, s.yaw_rad)

    frames = SimFrames(SimDepthCamera(world, cam, mount, seed=seed), cfg.camera.rate_hz, reported_pose)
    offset = np.zeros(3)

    def on_transition(tr: Transition) -> None:
        if progress:
            print(f"[{tr.t_s:7.2f} s] {tr.src} -> {tr.dst}: {tr.cause}", file=sys.stderr, flush=True)
        if tr.dst == Mode.READY.value:
            # Place the world: its start is where the vehicle will be after take-off (above where it stands).
            s = app.link.snapshot()
            home_d = float(np.nan_to_num(s.home_ned_m[2]))
            here = np.array([s.pos_ned_m[0], s.pos_ned_m[1], home_d - cfg.mission.takeoff_alt_m])
            offset[:] = world.start - here
            frames.offset = offset.copy()
            app.goal_ned = world.goal - offset

    wrap = None
    planner_faults = [f for f in faults if f.name.startswith("planner-")]
    if planner_faults:
        from flightstack.sim_faults import FaultyPlanner

        def wrap(p: Any) -> Any:
            faulty = FaultyPlanner(p, planner_faults[0].name)
            faulty.clock = app.now_s
            injector.faulty = faulty
            return faulty

    app = FlightApp(cfg, frames, planner=planner, on_transition=on_transition, wrap_planner=wrap,
                    recorders=recorders)
    monitor = Monitor()
    injector = None
    if faults:
        from flightstack.sim_injector import Injector

        injector = Injector(app, px4, frames, faults, asyncio.get_running_loop())
        injector.start()
    switch = None
    if rtg_switch is not None and px4 is not None:
        from flightstack.sim_gcs import ParamAt

        def since_planning() -> float:
            return app.now_s() - app.report.planning_s[0] if app.report.planning_s is not None else -math.inf

        switch = ParamAt(px4.gcs_port, rtg_switch[0], "FS_RTG", rtg_switch[1], since_planning).start()
    run = asyncio.create_task(app.run(install_signals=True))
    watch = asyncio.create_task(_watch(app, px4, world, offset, radius_m, monitor, progress))
    try:
        report = await run
    finally:
        watch.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await watch
        if injector is not None:
            injector.stop()
        if switch is not None:
            switch.stop()
    summary = _summary(world, cfg, app, report, monitor, px4, time.perf_counter() - wall0)
    if injector is not None:
        summary["faults"] = [o.to_json() for o in injector.outcomes]
    return MavlinkFlightResult(summary, report, monitor)


async def _watch(app: FlightApp, px4: Any, world: World, offset: np.ndarray, radius_m: float, monitor: Monitor,
                 progress: bool) -> None:
    """Samples the vehicle in the world's frame while the application plans; a collision ends the run."""
    last_print = 0.0
    while True:
        await asyncio.sleep(0.05)
        if app.mode not in (Mode.PLANNING, Mode.HOLD):
            continue
        if px4 is not None:
            pos = px4.truth().pos_ned_m + offset
        else:
            pos = app.link.snapshot().pos_ned_m + offset
        t = app.now_s()
        monitor.t.append(round(t, 3))
        monitor.pos.append([float(x) for x in pos])
        if monitor.collision is None and bool(world.collides(pos[None], radius_m)[0]):
            d, oid = world.nearest(pos[None])
            monitor.collision = {"t_s": round(t, 3), "obstacle": int(oid[0]), "clearance_m": round(float(d[0]), 3)}
            app.request_stop("collision (simulator)")
        if progress and t - last_print >= 5.0:
            last_print = t
            gap = float(np.linalg.norm((world.goal - pos)[:2]))
            st = app.streamer.stats() if app.streamer is not None else None
            rate = f", setpoints {st.rate_hz:.0f} Hz" if st is not None else ""
            print(f"[{t:7.2f} s] {app.mode.value}: {gap:.1f} m to the goal, clearance "
                  f"{float(world.distance(pos[None])[0]):.2f} m{rate}", file=sys.stderr, flush=True)


def _summary(world: World, cfg: OnboardConfig, app: FlightApp, report: AppReport, monitor: Monitor, px4: Any,
             wall_s: float) -> dict[str, Any]:
    from sim.metrics import episode_metrics

    collided = monitor.collision is not None
    reached = any(tr.cause.startswith("goal reached") for tr in report.transitions)
    outcome = "collision" if collided else ("goal" if reached else report.outcome)
    t = np.asarray(monitor.t) if monitor.t else np.zeros(1)
    pos = np.asarray(monitor.pos) if monitor.pos else world.start[None]
    m = episode_metrics(world, t, pos, outcome, report.plan_ms, wall_s)
    ms = np.asarray(report.plan_ms) if report.plan_ms else np.zeros(1)
    out: dict[str, Any] = {
        "success": outcome == "goal", "collided": collided, "outcome": outcome,
        "app_outcome": report.outcome, "error": report.error,
        "flight_time_s": m["flight_time_s"], "flight_dist_m": m["flight_dist_m"],
        "min_clearance_m": m["min_clearance_m"], "avg_vel_m_s": m["avg_vel_m_s"],
        "plan_ms_p50": round(float(np.percentile(ms, 50)), 2), "plan_ms_p99": round(float(np.percentile(ms, 99)), 2),
        "n_plans": len(report.plan_ms), "fallback_steps": report.fallback_steps, "gated_steps": report.gated_steps,
        "collision": monitor.collision, "mode_transitions": [tr.to_json() for tr in report.transitions],
        "interventions": {"gate_refusals": report.gated_steps, "fallback_steps": report.fallback_steps,
                          "watchdog": report.watchdog, "loop_guard_trips": report.loop_guard_trips,
                          "fence_refusals": report.fence_refusals, "fence_breaches": report.fence_breaches,
                          "prearm_refusals": report.prearm_refusals, "planner_errors": report.planner_errors,
                          "camera_errors": report.camera_errors, "gps_losses": report.gps_losses},
        "rtg_history": [{"t_s": a, "rtg": b, "why": c} for a, b, c in report.rtg], "wall_s": round(wall_s, 2),
        "vehicle": cfg.link.url,
    }
    st = None
    if px4 is not None and report.planning_s is not None:
        # the planning phase alone: before it the stream starts, after it MAVSDK's 20 Hz re-sending may follow
        st = px4.setpoint_stats(between=(app.t0 + report.planning_s[0], app.t0 + report.planning_s[1]))
        out["vehicle_transitions"] = px4.transitions()
    if st is not None and st["rate_hz"] is not None:
        out.update(setpoint_rate_hz=round(st["rate_hz"], 2),
                   setpoint_interval_p50_ms=round(1e3 * st["interval_p50_s"], 2),
                   setpoint_interval_p99_ms=round(1e3 * st["interval_p99_s"], 2),
                   setpoint_interval_max_ms=round(1e3 * st["interval_max_s"], 2),
                   setpoints_measured_at="the simulated PX4, on arrival")
    elif px4 is None and report.stream:  # an external vehicle: the streamer's own measure, where they leave
        out.update(setpoint_rate_hz=round(report.stream["rate_hz"], 2),
                   setpoint_interval_p50_ms=round(report.stream["interval_p50_ms"], 2),
                   setpoint_interval_p99_ms=round(report.stream["interval_p99_ms"], 2),
                   setpoint_interval_max_ms=round(report.stream["interval_max_ms"], 2),
                   setpoints_measured_at="the companion, on sending")
    return out


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    import json

    path.write_text(json.dumps(summary, indent=2, default=str) + "\n")
