"""The vehicle link: MAVSDK 4 (the native ``mavsdk.asyncio`` API) to PX4 — telemetry into a timestamped
:class:`VehicleSnapshot` in the project's NED frame, actions whose refusals carry PX4's own reason, and offboard
started the PX4 way.

Hazard: MAVSDK's offboard plugin re-sends the last setpoint by itself at about 20 Hz, so a hung application leaves
PX4 in offboard following a stale setpoint (its offboard-loss failsafe never fires). A watchdog must watch the
streamer (``SetpointStreamer.last.stamp_s``) and call :meth:`VehicleLink.hold` when it stalls.

Frames: PX4's local NED (LOCAL_POSITION_NED, MAVSDK's position_velocity_ned) in metres; yaw from north toward east
in radians. Acceleration is the EKF velocity differentiated on arrival and low-passed (``acc_tau_s``): it works on
PX4's onboard link and the simulated PX4 alike, where the alternative — HIGHRES_IMU's specific force rotated to NED
plus gravity — needs an IMU stream the simulated PX4 does not send and carries the airframe's vibration.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.offboard import (
    AccelerationNed,
    OffboardAsync,
    OffboardError,
    PositionNedYaw,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.server_utility import ServerUtilityAsync, StatusTextType
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from control.geo import GeoPoint
from control.streamer import SetpointStreamer
from core.aio import cancel_all

log = logging.getLogger(__name__)

DEFAULT_URL = "udpin://0.0.0.0:14540"
"""PX4 SITL's onboard API link (PX4 sends to 14540; the companion listens)."""
OFFBOARD = "OFFBOARD"


class LinkError(RuntimeError):
    """The vehicle link cannot do what was asked; the message says what and what to check."""


class CommandRefused(LinkError):
    """PX4 refused a command: MAVSDK's result and PX4's own reason (its latest STATUSTEXT), when it gave one."""

    def __init__(self, action: str, result: str, reason: str | None) -> None:
        self.action, self.result, self.reason = action, result, reason
        super().__init__(f"{action} refused by the vehicle: {result}" + (f" — PX4: {reason}" if reason else ""))


class FixType(str, Enum):
    NONE = "none"
    """No GPS, no fix or a 2D fix: no usable 3D position."""
    FIX_3D = "3d"
    """3D or DGPS fix."""
    RTK_FLOAT = "rtk_float"
    RTK_FIXED = "rtk_fixed"


_FIX = {"FIX_3D": FixType.FIX_3D, "FIX_DGPS": FixType.FIX_3D, "RTK_FLOAT": FixType.RTK_FLOAT,
        "RTK_FIXED": FixType.RTK_FIXED}
_NAN3 = np.full(3, np.nan)


@dataclass(frozen=True, eq=False)
class VehicleSnapshot:
    """The vehicle as the link last heard it. Each ``*_stamp_s`` is the monotonic time (the link's clock) that
    group last arrived — NaN before the first — so a reader computes its age instead of assuming."""

    stamp_s: float
    """When this snapshot was taken."""
    pos_ned_m: np.ndarray = field(default_factory=lambda: _NAN3.copy())
    vel_ned_m_s: np.ndarray = field(default_factory=lambda: _NAN3.copy())
    pos_stamp_s: float = math.nan
    """Position and velocity arrive together (LOCAL_POSITION_NED)."""
    acc_ned_m_s2: np.ndarray = field(default_factory=lambda: _NAN3.copy())
    """Differentiated, low-passed velocity (see the module docstring)."""
    acc_stamp_s: float = math.nan
    roll_rad: float = math.nan
    pitch_rad: float = math.nan
    yaw_rad: float = math.nan
    att_stamp_s: float = math.nan
    fix: FixType = FixType.NONE
    satellites: int = 0
    gps_stamp_s: float = math.nan
    home: GeoPoint | None = None
    home_ned_m: np.ndarray = field(default_factory=lambda: _NAN3.copy())
    """Home in PX4's local NED (HOME_POSITION x, y, z), which is about the EKF origin."""
    home_stamp_s: float = math.nan
    armed: bool = False
    armed_stamp_s: float = math.nan
    flight_mode: str = "UNKNOWN"
    """MAVSDK's FlightMode name: OFFBOARD, HOLD, TAKEOFF, LAND, POSCTL, ..."""
    mode_stamp_s: float = math.nan
    landed_state: str = "UNKNOWN"
    """ON_GROUND, TAKING_OFF, IN_AIR, LANDING or UNKNOWN."""
    landed_stamp_s: float = math.nan
    health_ok: bool = False
    """MAVSDK's health_all_ok: calibrations, local and global position, home — the vehicle is armable."""
    health_stamp_s: float = math.nan
    status_text: str = ""
    """The autopilot's latest STATUSTEXT."""
    status_severity: str = ""
    status_stamp_s: float = math.nan

    def age_s(self, stamp_field: str, now_s: float | None = None) -> float:
        """Age of one group, e.g. ``age_s("pos_stamp_s")``: inf before it first arrived."""
        t = getattr(self, stamp_field)
        return math.inf if math.isnan(t) else (self.stamp_s if now_s is None else now_s) - t




class VehicleLink:
    """The MAVSDK-backed vehicle link. ``connect()``, then read :meth:`snapshot`, command, stream; ``close()``.

    ``clock`` stamps telemetry on arrival (monotonic). ``acc_tau_s``: the acceleration low-pass time constant.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic, acc_tau_s: float = 0.1,
                 component: ComponentType = ComponentType.COMPANION_COMPUTER) -> None:
        self._clock, self._acc_tau_s, self._component = clock, acc_tau_s, component
        self._mavsdk: Mavsdk | None = None
        self._system: Any = None
        self.url = ""
        self._tasks: list[asyncio.Task] = []
        self._state: dict[str, Any] = {}
        self._last_vel: tuple[float, np.ndarray] | None = None
        self._updated = asyncio.Event()
        self._closed = False
        self.telemetry: Any = None
        self.action: Any = None
        self.offboard: Any = None
        self.mavlink_direct: Any = None
        """Raw MAVLink from the autopilot (e.g. RC_CHANNELS for control.rc_knob.follow_rc_channels)."""
        self._server_utility: Any = None

    # ---- connection -------------------------------------------------------------------------------------------

    async def connect(self, url: str = DEFAULT_URL, timeout_s: float = 10.0) -> None:
        """Open ``url`` and wait up to ``timeout_s`` for an autopilot; then follow its telemetry."""
        if self._mavsdk is not None:
            raise LinkError(f"already connected to {self.url}")
        self.url, self._closed = url, False
        route_mavsdk_logs()
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(self._component))
        try:
            await self._mavsdk.add_any_connection(url)
        except MavsdkConnectionError as exc:
            await self.close()
            raise LinkError(f"cannot open {url}: {exc} (is the port free and the URL right, e.g. "
                            f"{DEFAULT_URL}?)") from None
        system = await self._mavsdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            await self.close()
            raise LinkError(f"no vehicle on {url} after {timeout_s} s (is PX4 running and sending to this port?)")
        self._system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.mavlink_direct = MavlinkDirectAsync(system)
        self._server_utility = ServerUtilityAsync(system)
        tel = self.telemetry
        for name, gen, on in (
            ("pos_vel", tel.subscribe_position_velocity_ned(), self._on_pos_vel),
            ("attitude", tel.subscribe_attitude_euler(), self._on_attitude),
            ("gps", tel.subscribe_gps_info(), self._on_gps),
            ("home", tel.subscribe_home(), self._on_home),
            ("armed", tel.subscribe_armed(), lambda v: self._put("armed", armed=bool(v))),
            ("mode", tel.subscribe_flight_mode(), lambda v: self._put("mode", flight_mode=_name(v))),
            ("landed", tel.subscribe_landed_state(), lambda v: self._put("landed", landed_state=_name(v))),
            ("health", tel.subscribe_health_all_ok(), lambda v: self._put("health", health_ok=bool(v))),
            ("status", tel.subscribe_status_text(), self._on_status),
        ):
            self._tasks.append(asyncio.create_task(self._follow(name, gen, on), name=f"link-{name}"))

    async def server_component(self) -> Any:
        """The companion's MAVSDK server component (MAVLink component 191), for ParamServerAsync and
        MavlinkDirectServerAsync (control.params)."""
        if self._mavsdk is None:
            raise LinkError("not connected")
        return await self._mavsdk.server_component_by_type(self._component)

    async def close(self) -> None:
        """Cancel every task the link started and release MAVSDK (idempotent). Leaves the vehicle as it is: put
        it in hold first if it flies offboard."""
        self._closed = True
        tasks, self._tasks = self._tasks, []
        await cancel_all(tasks)
        mavsdk, self._mavsdk, self._system = self._mavsdk, None, None
        if mavsdk is not None:
            mavsdk.destroy()

    async def __aenter__(self) -> VehicleLink:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # ---- telemetry --------------------------------------------------------------------------------------------

    def snapshot(self) -> VehicleSnapshot:
        return VehicleSnapshot(self._clock(), **self._state)

    async def wait_for(self, predicate: Callable[[VehicleSnapshot], bool], timeout_s: float, what: str) -> \
            VehicleSnapshot:
        """Wait until ``predicate(snapshot)`` holds; LinkError naming ``what`` after ``timeout_s``."""
        async def _until() -> VehicleSnapshot:
            while not predicate(snap := self.snapshot()):
                self._updated.clear()
                await self._updated.wait()
            return snap
        try:
            return await asyncio.wait_for(_until(), timeout_s)
        except asyncio.TimeoutError:
            s = self.snapshot()
            raise LinkError(f"{what}: not within {timeout_s} s on {self.url} (mode {s.flight_mode}, armed "
                            f"{s.armed}, landed {s.landed_state}, last PX4 message: {s.status_text!r})") from None

    async def _follow(self, name: str, gen: Any, on: Callable[[Any], None]) -> None:
        try:
            async for value in gen:
                try:
                    on(value)
                except Exception:  # a malformed update must not end the subscription
                    log.exception("telemetry %s: bad update %r", name, value)
        finally:
            await gen.aclose()

    def _put(self, group: str, **values: Any) -> None:
        self._state.update(values)
        self._state[f"{group}_stamp_s"] = self._clock()
        self._updated.set()

    def _on_pos_vel(self, pv: Any) -> None:
        p, v = pv.position, pv.velocity
        now = self._clock()
        vel = np.array([v.north_m_s, v.east_m_s, v.down_m_s])
        self._put("pos", pos_ned_m=np.array([p.north_m, p.east_m, p.down_m]), vel_ned_m_s=vel)
        if self._last_vel is not None:
            t0, v0 = self._last_vel
            dt = now - t0
            if dt < 0.005:  # coalesced datagrams: no usable difference
                return
            raw = (vel - v0) / dt
            acc = self._state.get("acc_ned_m_s2")
            alpha = 1.0 if acc is None or self._acc_tau_s <= 0 else 1.0 - math.exp(-dt / self._acc_tau_s)
            self._put("acc", acc_ned_m_s2=raw if acc is None else acc + alpha * (raw - acc))
        self._last_vel = (now, vel)

    def _on_attitude(self, e: Any) -> None:
        self._put("att", roll_rad=math.radians(e.roll_deg), pitch_rad=math.radians(e.pitch_deg),
                  yaw_rad=math.radians(e.yaw_deg))

    def _on_gps(self, g: Any) -> None:
        self._put("gps", fix=_FIX.get(_name(g.fix_type), FixType.NONE), satellites=int(g.num_satellites))

    def _on_home(self, h: Any) -> None:
        ned = [getattr(h, k, math.nan) for k in ("local_north_m", "local_east_m", "local_down_m")]
        self._put("home", home=GeoPoint(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m),
                  home_ned_m=np.array([math.nan if x is None else x for x in ned], float))

    def _on_status(self, s: Any) -> None:
        self._put("status", status_text=str(s.text), status_severity=_name(s.type))

    # ---- actions ----------------------------------------------------------------------------------------------

    async def arm(self) -> None:
        await self._command("arm", lambda: self.action.arm())

    async def disarm(self) -> None:
        await self._command("disarm", lambda: self.action.disarm())

    async def takeoff(self, alt_m: float) -> None:
        """Take off to ``alt_m`` above home (PX4's Takeoff mode; arm first)."""
        await self._command("set takeoff altitude", lambda: self.action.set_takeoff_altitude(float(alt_m)))
        await self._command("takeoff", lambda: self.action.takeoff())

    async def land(self) -> None:
        await self._command("land", lambda: self.action.land())

    async def hold(self) -> None:
        """PX4's Hold (also what ends offboard safely)."""
        await self._command("hold", lambda: self.action.hold())

    async def _command(self, what: str, call: Callable[[], Any], reason_wait_s: float = 0.3) -> None:
        self._require()
        asked = self._clock()
        try:
            await call()
        except (ActionError, OffboardError) as exc:
            raise CommandRefused(what, _name(exc.result), await self._reason_since(asked, reason_wait_s)) from None

    async def _reason_since(self, t_s: float, wait_s: float) -> str | None:
        """PX4's STATUSTEXT about a refusal: PX4 sends it with (or just before or after) the denied ack."""
        deadline = self._clock() + wait_s
        while self._clock() < deadline:
            s = self.snapshot()
            if not math.isnan(s.status_stamp_s) and s.status_stamp_s >= t_s - 0.5:
                return s.status_text
            await asyncio.sleep(0.02)
        return None

    async def notify(self, severity: str, text: str) -> None:
        """A STATUSTEXT to the ground station from the companion (severity info | warning | error)."""
        self._require()
        kind = {"info": StatusTextType.INFO, "warning": StatusTextType.WARNING, "error": StatusTextType.ERROR}
        await self._server_utility.send_status_text(kind.get(severity, StatusTextType.WARNING), text)

    # ---- offboard ---------------------------------------------------------------------------------------------

    async def send_setpoint(self, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray,
                            yaw_deg: float) -> None:
        """The streamer's sender: SET_POSITION_TARGET_LOCAL_NED with position, velocity, acceleration and yaw."""
        p, v, a = (np.asarray(x, float) for x in (pos_ned_m, vel_ned_m_s, acc_ned_m_s2))
        await self.offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(float(p[0]), float(p[1]), float(p[2]), float(yaw_deg)),
            VelocityNedYaw(float(v[0]), float(v[1]), float(v[2]), float(yaw_deg)),
            AccelerationNed(float(a[0]), float(a[1]), float(a[2])))

    async def start_offboard(self, streamer: SetpointStreamer, warmup_s: float = 1.0, timeout_s: float = 3.0) -> None:
        """The PX4 way: stream setpoints for ``warmup_s`` first (the streamer, started here if it is not), then
        ask for offboard, then confirm PX4 reports OFFBOARD within ``timeout_s``. On failure the streamer keeps
        running (the caller decides: hold, retry) and the error says why."""
        self._require()
        streamer.start()
        limit_s = warmup_s * 3 + 1.0
        margin_s = 2.0 / streamer.config.rate_hz  # PX4 counts from the first setpoint it received, not we sent
        try:
            await streamer.wait_sends(1, timeout_s=limit_s)
            await asyncio.sleep(max(0.0, warmup_s + margin_s - streamer.streaming_s))
        except asyncio.TimeoutError:
            raise LinkError(f"offboard: the streamer sent no setpoint in {limit_s} s "
                            f"(last error: {streamer.last_error})") from None
        st = streamer.stats()
        if st.rate_hz < 2.0 or not streamer.running:
            raise LinkError(f"offboard: setpoints at {st.rate_hz:.1f} Hz (running {streamer.running}, errors "
                            f"{st.send_errors}); PX4 needs > 2 Hz before the switch")
        await self._command("offboard start", lambda: self.offboard.start())
        await self.wait_for(lambda s: s.flight_mode == OFFBOARD, timeout_s, "offboard: PX4 to report OFFBOARD")

    async def stop_offboard(self) -> None:
        """Leave offboard (MAVSDK switches PX4 to Hold and stops re-sending the last setpoint)."""
        await self._command("offboard stop", lambda: self.offboard.stop())

    def _require(self) -> None:
        if self._system is None:
            raise LinkError("not connected to a vehicle (call connect() first)")


def _name(v: Any) -> str:
    return getattr(v, "name", str(v))


_ROUTED = False


def route_mavsdk_logs() -> None:
    """MAVSDK's own log lines into Python's ``logging`` (logger ``mavsdk``) instead of its coloured stdout: the
    application's log handlers (journald under systemd) decide what is shown; its debug lines go to debug."""
    global _ROUTED
    if _ROUTED:
        return
    from mavsdk import LogLevel, log_subscribe

    mlog = logging.getLogger("mavsdk")
    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO, LogLevel.WARN: logging.WARNING,
              LogLevel.ERROR: logging.ERROR}

    def handler(level: LogLevel, message: str, file: str | None, line: int) -> bool:
        mlog.log(levels.get(level, logging.INFO), "%s", message)
        return True  # handled: MAVSDK prints nothing itself

    log_subscribe(handler)
    _ROUTED = True
