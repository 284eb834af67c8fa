"""The flight application (``flightstack run``): PX4 through MAVSDK, the camera into the map, the planner at 2 Hz,
the safety gate, and quintic setpoints at 50 Hz in offboard — one asyncio task per stage.

Stages and where they run:
- telemetry: :class:`control.link.VehicleLink`'s subscriptions (event loop); a pose task feeds the map's pose
  history from it;
- camera → map: frames are read and fused on the map thread (``FrameSource.read``, ``MapStage.integrate``);
- planner: at ``planner.rate_hz`` the map window and the commanded reference become an observation, the planner
  plans on the planner thread (DT inference never blocks the loop), the gate and the fallback decide what flies
  (:func:`safety.decision.decide`), and the streamer takes it;
- setpoint streamer: :class:`control.streamer.SetpointStreamer` at 50 Hz on absolute deadlines (event loop);
- RC knob: ``RC_CHANNELS`` through MAVSDK's MavlinkDirect into :class:`control.rc_knob.RCKnob`;
- ground station: the companion's parameters (:class:`control.params.ParamService`) and the operator commands
  MAV_CMD_USER_1..3 (:class:`control.params.OperatorCommands`).

The mission is an explicit state machine: BOOT → CONNECTED → READY → ARMING → TAKEOFF → PLANNING → HOLD → LANDING →
DONE, and FAILSAFE from anywhere; each transition is logged with its cause, kept in :attr:`FlightApp.transitions`
and sent to the ground station as a status text. Stopping (SIGINT/SIGTERM, :meth:`FlightApp.request_stop`): hold,
leave offboard, close every stage once; a second signal ends the process at once.

Safety around the planner (safety/): the gate and the geofence judge every plan (:class:`safety.geofence.
FencedGate`); a watchdog task at ``watchdog.rate_hz`` checks that depth frames, position telemetry, plan steps
and the setpoint stream are fresh while flying offboard (a stale one: hold in offboard until it has been fresh for
``recover_s``, or end the flight: FAILSAFE and PX4 Hold / Land), that the vehicle is inside the geofence (a breach:
hold, leave offboard, then PX4 Hold / Land / Return), beats the loop guard (a thread that stops MAVSDK's offboard
itself when the event loop hangs) and sends systemd ``WATCHDOG=1`` while everything it watches is fresh. Before
arming, the DT model is checked against its card and the runtime, and the goal against the fence.

Heap: once the planner is loaded and the link is up, what start-up made (modules, the model, the configs) is
collected once and frozen out of Python's cyclic collector (:func:`freeze_start_up`).
A full collection holds the GIL, so every thread stops while it scans the heap; unfrozen, one of them held the loop
for 124-157 ms on a loaded 2-core machine (docs/decisions.md D74), past the setpoint watchdog's 0.1 s.

systemd (Type=notify): ``READY=1`` once the vehicle link and the ground-station services are up (CONNECTED) —
not at READY, which waits for PX4's health and a GPS fix for as long as that takes and must not fail the unit's
start; ``STATUS=<mode>: <cause>`` at every transition; ``STOPPING=1`` on the way out.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import logging
import signal
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from control.geo import GeoPoint, to_ned
from control.link import FixType, LinkError, VehicleLink
from control.params import (
    ParamTable,
)
from control.rc_knob import KnobReading, RCKnob
from control.streamer import SetpointStreamer
from core.aio import cancel_all
from core.heap import freeze_start_up
from flightstack.app_flight import FlightMixin
from flightstack.app_gcs import GroundStationMixin
from flightstack.app_record import RecordingMixin
from flightstack.app_safety import SafetyMixin
from flightstack.app_stages import StagesMixin
from flightstack.app_state import FLYING, AppReport, Mode, Transition  # noqa: F401 (their home for callers)
from flightstack.flight_log import FlightLog
from flightstack.onboard_config import OnboardConfig, repo_path
from flightstack.stages import FrameSource, Latest, MapStage
from perception.pointcloud import DepthToCloud
from planner.protocol import Planner
from planner.registry import load_planners_config, make_planner
from safety.gate import Gate
from safety.geofence import FencedGate, Geofence
from safety.model_check import model_hashes
from safety.notify import Notifier
from safety.watchdog import LoopGuard, Watchdog

log = logging.getLogger("flightstack")


class FlightApp(FlightMixin, SafetyMixin, GroundStationMixin, RecordingMixin, StagesMixin):
    """The onboard application. ``await FlightApp(cfg, frames).run()``; everything it starts, it stops."""

    def __init__(self, cfg: OnboardConfig, frames: FrameSource | None = None,
                 clock: Callable[[], float] = time.monotonic, planner: Planner | None = None,
                 on_transition: Callable[[Transition], None] | None = None,
                 wrap_planner: Callable[[Planner], Planner] | None = None,
                 recorders: tuple[Any, ...] = ()) -> None:
        self.cfg, self.frames, self.clock = cfg, frames, clock
        self.t0 = clock()
        self.mode = Mode.BOOT
        self.report = AppReport()
        self.on_transition = on_transition
        self.link = VehicleLink(clock=clock)
        self.gate = Gate(dataclasses.replace(cfg.gate, max_speed_m_s=min(cfg.gate.max_speed_m_s,
                                                                         cfg.planner.speed_max_m_s)), cfg.fallback)
        self.fence = Geofence(cfg.geofence)
        self.checked = FencedGate(self.gate, self.fence)
        """What every plan passes: the gate, then the fence."""
        self.watchdog = Watchdog(cfg.watchdog)
        self.guard = LoopGuard(cfg.watchdog.loop_timeout_s, self._guard_make_safe)
        self.notifier = Notifier()
        self._planner = planner
        self._wrap_planner = wrap_planner
        """Wraps the planner once built (fault injection: ``flightstack sim --fault planner-crash@T``)."""
        self.goal_ned: np.ndarray | None = None
        self.knob = RCKnob(cfg.rc)
        self.rc_reading: Latest[KnobReading] = Latest()
        self.map: MapStage | None = None
        self.streamer: SetpointStreamer | None = None
        self.params: ParamTable | None = None
        self._stop: asyncio.Event | None = None  # made in run(): an Event binds to the running loop
        self._start_asked: asyncio.Event | None = None
        self._tasks: list[asyncio.Task] = []
        self._services: list[Any] = []
        self._map_exec = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="map")
        self._plan_exec = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="planner")
        self._stop_cause: str | None = None
        self._abort = False
        self._land = False
        self._signals = 0
        self._held: set[str] = set()
        """Inputs the watchdog holds the vehicle for (plans are made and checked, not flown)."""
        self._acting_on: frozenset[str] = frozenset()
        """Inputs whose staleness the watchdog acts on in this phase (none on the ground)."""
        self._planning = False
        self._end: tuple[str, str] | None = None
        """(PX4 action after leaving offboard: hold, land or rtl; cause) where a safety check ends the flight."""
        self._stream_cut = False
        """The loop guard stopped offboard: no setpoint goes out again in this flight (it would restart
        MAVSDK's re-sending)."""
        self._model_hashes: dict[str, str] | None = None
        self.record_cfg = cfg.recorder
        self._perception: Any = None
        self.flog = FlightLog(*recorders)
        """The flight recorder and the rerun view, where asked for (``--record``, ``--rerun``)."""
        for r in recorders:
            if getattr(r, "on_error", False) is None:
                r.on_error = self._recorder_failed
        self._loop: asyncio.AbstractEventLoop | None = None
        self._steps = 0

    # ---- the state machine ------------------------------------------------------------------------------------

    def now_s(self) -> float:
        return self.clock() - self.t0

    def _to(self, mode: Mode, cause: str) -> None:
        if mode is self.mode:
            return
        tr = Transition(self.now_s(), self.mode.value, mode.value, cause)
        self.report.transitions.append(tr)
        log.info("%s -> %s: %s", tr.src, tr.dst, cause)
        self.mode = mode
        self.flog.mode(self.clock(), tr.t_s, tr.src, tr.dst, cause)
        self.notifier.status(f"{mode.value}: {cause}")
        if self.on_transition is not None:
            self.on_transition(tr)
        self._spawn(self._say("info" if mode is not Mode.FAILSAFE else "error", f"{mode.value}: {cause}"),
                    f"status-{len(self.report.transitions)}", keep=False)

    async def _say(self, severity: str, text: str) -> None:
        with contextlib.suppress(Exception):  # the ground station hearing us is best effort
            await self.link.notify(severity, text[:50])

    def request_stop(self, cause: str) -> None:
        """End the run: hold, leave offboard, close (what SIGINT/SIGTERM do)."""
        if self._stop_cause is None:
            self._stop_cause = cause
        if self._stop is not None:
            self._stop.set()

    def _on_signal(self, signame: str) -> None:
        self._signals += 1
        if self._signals > 1:
            log.error("second %s: exiting now", signame)
            raise SystemExit(130)
        self.request_stop(f"{signame} received")

    # ---- the run ----------------------------------------------------------------------------------------------

    async def run(self, install_signals: bool = False) -> AppReport:
        loop = self._loop = asyncio.get_running_loop()
        self._stop, self._start_asked = asyncio.Event(), asyncio.Event()
        if self._stop_cause is not None:
            self._stop.set()
        if install_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, self._on_signal, sig.name)
        self.guard.start()
        try:
            self._spawn(self._watchdog_loop(), "watchdog")
            mission = asyncio.create_task(self._mission(), name="mission")
            stopper = asyncio.create_task(self._stop.wait(), name="stop-wait")
            done, _ = await asyncio.wait({mission, stopper}, return_when=asyncio.FIRST_COMPLETED)
            if mission not in done:
                mission.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await mission
                if self.report.outcome == "stopped" and self._stop_cause:
                    log.warning("stopping: %s", self._stop_cause)
            else:
                stopper.cancel()
                exc = mission.exception()
                if exc is not None:
                    self.report.outcome, self.report.error = "error", f"{type(exc).__name__}: {exc}"
                    log.error("mission failed: %s", self.report.error)
            await self._safe_stop(self._stop_cause or self.report.outcome)
        finally:
            self.notifier.send("STOPPING=1")
            await self._close()
            self.report.recordings = [dataclasses.asdict(r) if dataclasses.is_dataclass(r) else r
                                      for r in self.flog.close() if r is not None]
            self.guard.close()
            self.notifier.close()
            if install_signals:
                for sig in (signal.SIGINT, signal.SIGTERM):
                    loop.remove_signal_handler(sig)
        return self.report

    async def _mission(self) -> None:
        cfg = self.cfg
        await self._boot()
        self.report.heap_frozen = freeze_start_up()
        self._record_config()
        self._to(Mode.CONNECTED, f"vehicle on {cfg.link.url}")
        await self._ground_station()
        self.notifier.ready(f"CONNECTED: vehicle on {cfg.link.url}")
        await self._wait_ready()
        while True:
            if not cfg.mission.autostart:
                await self._say("info", "flightstack ready: send START")
                await self._start_asked.wait()
                self._start_asked.clear()
            if self.goal_ned is None:
                raise LinkError("no goal: set mission.goal_lat_deg/goal_lon_deg or send START with lat/lon")
            outcome = await self._fly()
            self.report.outcome = outcome
            if cfg.mission.exit_when_done or outcome in ("failsafe", "refused"):
                return

    async def _boot(self) -> None:
        cfg = self.cfg
        if self._planner is None:
            pcfg = load_planners_config(repo_path(cfg.planner.planners_config))
            self._planner = await asyncio.get_running_loop().run_in_executor(
                self._plan_exec, lambda: make_planner(cfg.planner.planner, pcfg, repo_path(cfg.planner.model),
                                                      cfg.planner.rtg, self.checked.check))
        if self._wrap_planner is not None:
            self._planner = self._wrap_planner(self._planner)
        if cfg.planner.planner == "dt":  # what the planner loaded, for the pre-arm check to compare with
            with contextlib.suppress(ValueError, OSError):
                self._model_hashes = model_hashes(repo_path(cfg.planner.model))
        if self.frames is not None:
            from flightstack.onboard_config import load_onboard_perception

            perc = load_onboard_perception(repo_path(cfg.camera.perception_config))
            obs = cfg.observation
            vmap = dataclasses.replace(perc.voxel_map, shape=tuple(obs.shape), res_m=obs.res_m)
            self.map = MapStage(DepthToCloud(perc.pointcloud, perc.mount), vmap, tuple(obs.shape), obs.res_m,
                                cfg.camera.swept_radius_m)
            self._perception = perc
            if self.flog.active:
                self.map.on_fused = self._on_fused
        await self.link.connect(cfg.link.url, cfg.link.connect_timeout_s)

    async def _wait_ready(self) -> None:
        cfg = self.cfg
        try:
            s = await self.link.wait_for(
                lambda s: s.health_ok and s.home is not None and s.fix is not FixType.NONE
                and s.age_s("pos_stamp_s") < cfg.link.telemetry_timeout_s, cfg.link.ready_timeout_s,
                "PX4 healthy, home set, a 3D fix and position telemetry")
        except (LinkError, asyncio.TimeoutError) as exc:
            s = self.link.snapshot()
            raise LinkError(f"vehicle not ready after {cfg.link.ready_timeout_s} s: health ok {s.health_ok}, home "
                            f"{'set' if s.home is not None else 'unset'}, GPS {s.fix.value} ({exc})") from None
        m = cfg.mission
        if m.goal_lat_deg is not None and m.goal_lon_deg is not None:
            self.goal_ned = self._goal_from(m.goal_lat_deg, m.goal_lon_deg, s.home)
        self._spawn(self._pose_feed(), "pose-feed")
        if self.map is not None and self.frames is not None:
            self._spawn(self._map_loop(), "map")
        self.set_geofence(cfg.geofence, s.home_ned_m)
        self.watchdog.watch(["telemetry", *(["depth"] if self.map is not None else [])], self.clock())
        self._to(Mode.READY, f"PX4 healthy, GPS {s.fix.value}, home set")
        if m.autostart:
            self._start_asked.set()

    def _goal_from(self, lat: float, lon: float, home: GeoPoint) -> np.ndarray:
        """A geodetic goal in PX4's local NED (through home), at the mission's altitude."""
        ned = np.asarray(to_ned(lat, lon, home.alt_amsl_m, home), dtype=float).reshape(3)
        ned = ned + np.nan_to_num(self.link.snapshot().home_ned_m)  # home's own local position (about 0)
        ned[2] = float(np.nan_to_num(self.link.snapshot().home_ned_m[2])) - self.cfg.mission.takeoff_alt_m
        return ned

    async def _leave_offboard(self) -> None:
        """The stream ends, then PX4 to Hold (offboard stop) right after. Not the reverse: a
        setpoint sent while the stop waits for PX4's ack makes MAVSDK start re-sending it at 20 Hz again, for
        the rest of the flight (through the landing). Until the stop, PX4 holds MAVSDK's re-sent last setpoint;
        the stop ends that re-sending first, so a refused Hold still leaves PX4 without a stream (its failsafe)."""
        in_offboard = self.link.snapshot().flight_mode == "OFFBOARD"
        await self._close_streamer()
        with contextlib.suppress(LinkError):
            if in_offboard:
                await self.link.stop_offboard()

    async def _close_streamer(self) -> None:
        if self.streamer is not None:
            self.report.stream = dataclasses.asdict(self.streamer.stats())
            await self.streamer.close()
        self.guard.disarm()
        self.watchdog.unwatch(["setpoint", "plan"])
        self._acting_on = frozenset()

    async def _safe_stop(self, cause: str) -> None:
        """Whatever was happening: a flying vehicle is left in PX4's Hold, the stream stopped."""
        s = self.link.snapshot()
        if self.streamer is not None and self.streamer.running and s.flight_mode == "OFFBOARD":
            self.streamer.hold_at_reference()
            await self._leave_offboard()
            self._to(Mode.HOLD, f"stop: {cause}; PX4 holds")
        await self._close_streamer()

    async def _close(self) -> None:
        tasks, self._tasks = self._tasks, []
        await cancel_all(tasks, swallow_errors=True)
        for svc in self._services:
            with contextlib.suppress(Exception):
                await svc.close()
        self._services = []
        await self.link.close()
        if self.frames is not None:
            with contextlib.suppress(Exception):
                self.frames.close()
        self._map_exec.shutdown(wait=True, cancel_futures=True)
        self._plan_exec.shutdown(wait=True, cancel_futures=True)

    def _spawn(self, coro: Any, name: str, keep: bool = True) -> asyncio.Task:
        """A task closed with the application; ``keep`` False: a short one (a status text), forgotten once done."""
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks.append(task)
        if not keep:
            task.add_done_callback(lambda t: self._tasks.remove(t) if t in self._tasks else None)
        return task


def run_app(cfg: OnboardConfig, frames: FrameSource | None = None, recorders: tuple[Any, ...] = ()) -> AppReport:
    """``flightstack run``: the application in the foreground with SIGINT/SIGTERM handled."""
    return asyncio.run(FlightApp(cfg, frames, recorders=recorders).run(install_signals=True))
