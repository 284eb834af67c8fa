"""The simulated PX4's flight logic: arming, flight modes, takeoff/land/return, offboard rules and failsafes, the
land detector, and the setpoint each mode gives the position controller (:class:`sim.dynamics.Multicopter`).

Synchronous and free of I/O: :class:`sim.vehicle.SimPX4` calls it under one lock from its receive thread
(commands, setpoints, RC) and its physics thread (:meth:`Commander.tick`), and gets its messages to the operator
through ``notify(severity, text)``. Mode changes are logged with their cause (:attr:`Commander.transitions`).

PX4 behaviour followed (commander, navigator, failsafe framework), and where the sim simplifies:

* Arming is refused with "Arming denied: <reason>" (STATUSTEXT CRITICAL, ACK TEMPORARILY_REJECTED) while a
  configured refusal is set or the GPS has no 3D fix. Disarming in the air needs the force code 21196
  ("Disarming denied: not landed"). Auto-disarm: COM_DISARM_LAND s after landing, COM_DISARM_PRFLT s after arming
  without taking off.
* Takeoff climbs to MIS_TAKEOFF_ALT above home (or to the command's param7, AMSL as PX4 reads it) in AUTO/TAKEOFF,
  then holds that point in AUTO/LOITER once within NAV_MC_ALT_RAD of it (PX4's acceptance).
* Offboard: a switch is refused ("Switching to Offboard is currently not possible") unless setpoints have arrived
  at >= 2 Hz (no gap over 0.5 s) for >= 1 s. Once in offboard, a setpoint older than COM_OF_LOSS_T leaves it:
  "Failsafe activated: offboard control lost, switching to <mode>" and the mode of COM_OBL_RC_ACT (stick modes
  without RC end in Hold, as PX4's fallback chain does). PX4 itself sends "Failsafe activated" as STATUSTEXT and the
  cause and target mode as an event; the sim puts them in one STATUSTEXT.
* Stick modes (Position, Altitude, Stabilized) need RC; sticks are not simulated, so the vehicle holds position.
  Losing RC in one of them while armed enters Hold. PX4's RC-loss action NAV_RCL_ACT is not simulated otherwise.
* Return: climb to RTL_RETURN_ALT (if lower), fly home, land. Missions are not simulated: Mission is refused as
  PX4 refuses it with no mission uploaded.
* Disarmed in the air (terminate, forced disarm) the vehicle falls freely to the ground.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim.dynamics import G_M_S2, Multicopter, VehicleState
from sim.vehicle_link import SetpointLog
from sim.vehicle_px4 import (
    HOLD,
    LAND,
    MISSION,
    MODE_TEXT,
    OFFBOARD,
    OFFBOARD_LOSS_ACTIONS,
    RTL,
    STICK_MODES,
    TAKEOFF,
    FlightMode,
    Home,
    Setpoint,
    global_to_ne,
    mode_from_custom,
)
from sim.vehicle_telemetry import GpsState

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
WARNING = mavlink.MAV_SEVERITY_WARNING
INFO = mavlink.MAV_SEVERITY_INFO
FORCE_DISARM = 21196
OFFBOARD_MAX_GAP_S = 0.5
"""PX4's documented offboard requirement: setpoints at more than 2 Hz."""
OFFBOARD_MIN_STREAM_S = 1.0
"""... for this long before the switch (PX4's docs ask for a stream before the switch; MAVSDK sends one)."""
ON_GROUND_M = 0.05
AIRBORNE_M = 0.3
RTL_HOME_RADIUS_M = 1.0


@dataclass(frozen=True)
class Command:
    """COMMAND_LONG or COMMAND_INT, read alike: params 1-4, then latitude/longitude (deg, NaN: none) and
    param7/z."""

    command: int
    p1: float = math.nan
    p2: float = math.nan
    p3: float = math.nan
    p4: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    p7: float = math.nan


@dataclass(frozen=True)
class Transition:
    stamp_s: float
    old: str
    new: str
    cause: str


class Commander:
    """PX4's commander and navigator, as much of them as the sim needs."""

    def __init__(self, dyn: Multicopter, params: dict[str, float], home: Home, home_ned_m: np.ndarray,
                 notify: Callable[[int, str], None], now_s: float):
        self.dyn = dyn
        self.params = params
        self.home = home
        self.home_ned_m = np.array(home_ned_m, dtype=float)
        self.ground_z = float(home_ned_m[2])
        self.notify = notify
        self.armed = False
        self.mode: FlightMode = HOLD
        self.transitions: list[Transition] = [Transition(now_s, "", HOLD.name, "boot")]
        self.gps = GpsState()
        self.arming_refusal: str | None = None
        self.offboard_refusal: str | None = None
        self.setpoints = SetpointLog()
        self.offboard_sp: Setpoint | None = None
        self.rc_channels: tuple[int, ...] | None = None
        self._rc_stamp: float | None = None
        self._target = self.dyn.state().pos_ned_m  # the point the hold-like modes and takeoff fly to
        self._rtl_phase = "climb"
        self.armed_at_s = 0.0
        self._airborne = False
        self._landed_at: float | None = None
        self._sp_z = self.ground_z  # the setpoint's down position of the last tick (land-detector intent)

    # --- queries -------------------------------------------------------------------------------------------

    def truth(self) -> VehicleState:
        return self.dyn.state()

    def estimate(self) -> VehicleState:
        return getattr(self.dyn, "estimate", self.dyn.state)()

    def height_m(self) -> float:
        return self.ground_z - float(self.dyn.pos[2])

    def prearm_failure(self) -> str | None:
        """Why arming would be refused now (PX4's pre-flight checks, as far as simulated), or None."""
        if self.arming_refusal:
            return self.arming_refusal
        if self.gps.fix_type < mavlink.GPS_FIX_TYPE_3D_FIX:
            return "GPS fix too low"
        return None

    def rc_present(self, now_s: float) -> bool:
        return self._rc_stamp is not None and now_s - self._rc_stamp <= self.params["COM_RC_LOSS_T"]

    def landed_state(self) -> int:
        if not self.armed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND if self.height_m() < ON_GROUND_M else \
                mavlink.MAV_LANDED_STATE_IN_AIR
        if self.mode == TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self._landed_at is not None or not self._airborne:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.mode == LAND or (self.mode == RTL and self._rtl_phase == "land"):
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def offboard_signal_ok(self, now_s: float) -> bool:
        """The stream PX4 wants before a switch to offboard: >= 2 Hz for >= 1 s, up to now."""
        start = self.setpoints.stream_started(now_s, OFFBOARD_MAX_GAP_S)
        return start is not None and now_s - start >= OFFBOARD_MIN_STREAM_S

    # --- inputs --------------------------------------------------------------------------------------------

    def on_setpoint(self, sp: Setpoint) -> None:
        self.setpoints.add(sp.stamp_s)
        self.offboard_sp = sp

    def on_rc_override(self, channels: list[int], now_s: float) -> None:
        """RC_CHANNELS_OVERRIDE's 18 channels: 0 and UINT16_MAX mean "not overridden" and read as unused."""
        if not self.rc_present(now_s) and self._rc_stamp is not None:
            self.notify(INFO, "Manual control regained")
        self.rc_channels = tuple(65535 if c in (0, 65535, 65534) else int(c) for c in channels)
        self._rc_stamp = now_s

    def command(self, cmd: Command, now_s: float) -> int:
        """Run one command addressed to the autopilot; its MAV_RESULT."""
        if cmd.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(now_s) if cmd.p1 >= 0.5 else self._disarm(cmd.p2 == FORCE_DISARM, now_s)
        if cmd.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(cmd, now_s)
        if cmd.command == mavlink.MAV_CMD_NAV_LAND:
            return self._switch(LAND, "MAV_CMD_NAV_LAND", now_s)
        if cmd.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._switch(RTL, "MAV_CMD_NAV_RETURN_TO_LAUNCH", now_s)
        if cmd.command == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(cmd.p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return UNSUPPORTED  # PX4 maps a few base-mode-only requests; nobody sends them any more
            mode = mode_from_custom(int(cmd.p2), int(cmd.p3) if math.isfinite(cmd.p3) else 0)
            if mode is None:
                return UNSUPPORTED
            return self._switch(mode, "MAV_CMD_DO_SET_MODE", now_s)
        return UNSUPPORTED

    # --- arming and modes ----------------------------------------------------------------------------------

    def _arm(self, now_s: float) -> int:
        if self.armed:
            return ACCEPTED
        reason = self.prearm_failure()
        if reason:
            self.notify(CRITICAL, f"Arming denied: {reason}")
            return REJECTED
        if self.mode == OFFBOARD and not self.offboard_signal_ok(now_s):
            self.notify(CRITICAL, "Arming denied: offboard signal lost")
            return REJECTED
        self.armed, self.armed_at_s, self._airborne, self._landed_at = True, now_s, False, None
        self._target = self.dyn.state().pos_ned_m
        self.notify(INFO, "Armed by external command")
        return ACCEPTED

    def _disarm(self, force: bool, now_s: float, why: str = "Disarmed by external command") -> int:
        if not self.armed:
            return ACCEPTED
        if not force and self.landed_state() != mavlink.MAV_LANDED_STATE_ON_GROUND:
            self.notify(CRITICAL, "Disarming denied: not landed")
            return REJECTED
        self.armed = False
        self.notify(INFO, why)
        return ACCEPTED

    def _takeoff(self, cmd: Command, now_s: float) -> int:
        if not self.armed:
            self.notify(CRITICAL, "Takeoff denied: vehicle not armed")
            return REJECTED
        pos = self.dyn.state().pos_ned_m
        # param7 is AMSL, as PX4 reads it (MAVSDK leaves it NaN: MIS_TAKEOFF_ALT above home)
        down = self.home.alt_m - cmd.p7 if math.isfinite(cmd.p7) else self.ground_z - self.params["MIS_TAKEOFF_ALT"]
        target = np.array([pos[0], pos[1], min(down, self.ground_z - 0.5)])
        if math.isfinite(cmd.lat_deg) and math.isfinite(cmd.lon_deg):
            target[:2] = global_to_ne(self.home, cmd.lat_deg, cmd.lon_deg)
        result = self._switch(TAKEOFF, "MAV_CMD_NAV_TAKEOFF", now_s)
        if result == ACCEPTED:
            self._target = target
        return result

    def _switch(self, mode: FlightMode, cause: str, now_s: float) -> int:
        """A requested mode change: refused with PX4's message where PX4 would refuse it."""
        refusal = None
        if mode == OFFBOARD and (self.offboard_refusal or not self.offboard_signal_ok(now_s)):
            refusal = self.offboard_refusal or "no offboard setpoint stream"
        elif mode in STICK_MODES and not self.rc_present(now_s):
            refusal = "no RC"
        elif mode == MISSION:
            refusal = "no mission"
        elif mode in (TAKEOFF, RTL) and not self.armed:
            refusal = "not armed"
        if refusal is not None:
            self.notify(CRITICAL, f"Switching to {MODE_TEXT[mode]} is currently not possible")
            self._log(now_s, self.mode, self.mode, f"{cause}: {MODE_TEXT[mode]} refused ({refusal})")
            return REJECTED
        self.set_mode(mode, cause, now_s)
        return ACCEPTED

    def set_mode(self, mode: FlightMode, cause: str, now_s: float) -> None:
        """Enter a mode (no checks): the hold-like modes hold where the vehicle is now."""
        if mode != self.mode:
            self._log(now_s, self.mode, mode, cause)
        self.mode = mode
        self._target = self.dyn.state().pos_ned_m
        if mode == TAKEOFF:  # until _takeoff sets it: MIS_TAKEOFF_ALT straight up
            self._target[2] = self.ground_z - self.params["MIS_TAKEOFF_ALT"]
        self._rtl_phase = "climb"

    def _log(self, now_s: float, old: FlightMode, new: FlightMode, cause: str) -> None:
        self.transitions.append(Transition(now_s, old.name, new.name, cause))

    # --- the physics tick ----------------------------------------------------------------------------------

    def tick(self, now_s: float) -> None:
        """One step of 1/rate_hz: failsafes, the mode's setpoint into the dynamics, the land detector."""
        self._failsafes(now_s)
        if self.armed:
            pos_sp, vel_ff, acc_ff, yaw_sp = self._mode_setpoint()
            self._sp_z = float(pos_sp[2]) if vel_ff[2] <= 0.0 else self.ground_z
            self.dyn.step(pos_sp, vel_ff, acc_ff, yaw_sp)
        else:
            self._fall()
        self._ground_contact()
        if self.armed:
            self._land_detector(now_s)

    def _failsafes(self, now_s: float) -> None:
        last = self.setpoints.last()
        if self.mode == OFFBOARD and (last is None or now_s - last > self.params["COM_OF_LOSS_T"]):
            self._offboard_lost(now_s)
        rc_lost = self._rc_stamp is not None and not self.rc_present(now_s)
        if rc_lost and self.rc_channels is not None:
            self.rc_channels = None
            self.notify(CRITICAL, "Manual control lost")
            if self.armed and self.mode in STICK_MODES:
                self.notify(CRITICAL, "Failsafe activated: manual control lost, switching to Hold")
                self.set_mode(HOLD, "failsafe: manual control lost", now_s)
        if self.mode == TAKEOFF and self.height_m() >= self.ground_z - self._target[2] - self.params["NAV_MC_ALT_RAD"]:
            target = self._target.copy()
            self.set_mode(HOLD, "takeoff complete", now_s)
            self._target = target
        if self.mode == RTL:
            self._rtl_progress()

    def _offboard_lost(self, now_s: float) -> None:
        action = int(self.params["COM_OBL_RC_ACT"])
        mode = OFFBOARD_LOSS_ACTIONS.get(action, HOLD)
        if mode in STICK_MODES and not self.rc_present(now_s):
            mode = HOLD
        if not self.armed:  # no failsafe while disarmed; the mode just cannot run
            self.set_mode(HOLD, "offboard signal lost (disarmed)", now_s)
            return
        if mode is None:
            self.notify(CRITICAL, "Failsafe activated: offboard control lost, disarming")
            self.set_mode(HOLD, f"failsafe: offboard control lost (COM_OBL_RC_ACT {action})", now_s)
            self._disarm(True, now_s, "Disarmed by failsafe")
            return
        self.notify(CRITICAL, f"Failsafe activated: offboard control lost, switching to {MODE_TEXT[mode]}")
        self.set_mode(mode, f"failsafe: offboard control lost (COM_OBL_RC_ACT {action})", now_s)

    def _rtl_progress(self) -> None:
        pos = self.dyn.state().pos_ned_m
        ret_z = self.ground_z - self.params["RTL_RETURN_ALT"]
        if self._rtl_phase == "climb":
            self._target = np.array([self._target[0], self._target[1], min(ret_z, self._target[2])])
            if pos[2] <= self._target[2] + 0.5:
                self._rtl_phase = "return"
                self._target = np.array([self.home_ned_m[0], self.home_ned_m[1], self._target[2]])
        elif self._rtl_phase == "return" and np.hypot(*(pos[:2] - self.home_ned_m[:2])) < RTL_HOME_RADIUS_M:
            self._rtl_phase = "land"

    def _mode_setpoint(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float | None]:
        """(pos_sp, vel_ff, acc_ff, yaw_sp) for the position controller, from the mode."""
        s = self.dyn.state()
        zero = np.zeros(3)
        if self.mode == OFFBOARD and self.offboard_sp is not None:
            return self._offboard_setpoint(s)
        if self.mode == LAND or (self.mode == RTL and self._rtl_phase == "land"):
            # descend at MPC_LAND_SPEED: the position term is held at zero, the feed-forward sets the rate
            return (np.array([self._target[0], self._target[1], s.pos_ned_m[2]]),
                    np.array([0.0, 0.0, self.params["MPC_LAND_SPEED"]]), zero, None)
        return self._target.copy(), zero, zero, None

    def _offboard_setpoint(self, s: VehicleState) -> tuple[np.ndarray, np.ndarray, np.ndarray, float | None]:
        sp = self.offboard_sp
        pos_nan, vel_nan, acc_nan = np.isnan(sp.pos_ned_m), np.isnan(sp.vel_ned_m_s), np.isnan(sp.acc_ned_m_s2)
        # An ignored position leaves the axis to the velocity (or, with that ignored too, the acceleration):
        # the controller's position error is zeroed by aiming at where the vehicle is.
        pos_sp = np.where(pos_nan, s.pos_ned_m, sp.pos_ned_m)
        vel_ff = np.where(vel_nan, np.where(pos_nan & ~acc_nan, s.vel_ned_m_s, 0.0), sp.vel_ned_m_s)
        acc_ff = np.where(acc_nan, 0.0, sp.acc_ned_m_s2)
        yaw_sp = None
        if math.isfinite(sp.yaw_rad):
            yaw_sp = sp.yaw_rad
        elif math.isfinite(sp.yaw_rate_rad_s) and self.dyn.cfg.yaw_p > 0:
            yaw_sp = s.yaw_rad + sp.yaw_rate_rad_s / self.dyn.cfg.yaw_p  # the P loop then turns at that rate
        return pos_sp, vel_ff, acc_ff, yaw_sp

    def _fall(self) -> None:
        """Motors off: free fall until the ground (the dynamics' controller is bypassed)."""
        if self.height_m() > 1e-3 or self.dyn.vel[2] < 0.0:
            self.dyn.vel[2] += G_M_S2 * self.dyn.dt
            self.dyn.pos += self.dyn.vel * self.dyn.dt
        else:
            self.dyn.vel[:] = 0.0

    def _ground_contact(self) -> None:
        """The dynamics have no ground; the vehicle cannot sink below home's altitude."""
        if self.dyn.pos[2] > self.ground_z:
            self.dyn.pos[2] = self.ground_z
            self.dyn.vel[2] = min(float(self.dyn.vel[2]), 0.0)
            if not self.armed:
                self.dyn.vel[:] = 0.0

    def _land_detector(self, now_s: float) -> None:
        h = self.height_m()
        if h > AIRBORNE_M:
            self._airborne = True
        on_ground = h < ON_GROUND_M and abs(float(self.dyn.vel[2])) < 0.3
        wants_down = self._sp_z >= self.ground_z - 0.1
        if self._airborne and on_ground and wants_down and self.mode != TAKEOFF:
            if self._landed_at is None:
                self._landed_at = now_s
                self.notify(INFO, "Landing detected")
            delay = self.params["COM_DISARM_LAND"]
            if delay > 0 and now_s - self._landed_at >= delay:
                self._disarm(True, now_s, "Disarmed by landing")
        elif not on_ground:
            self._landed_at = None
        delay = self.params["COM_DISARM_PRFLT"]
        if (self.armed and not self._airborne and on_ground and self.mode != TAKEOFF and delay > 0
                and now_s - self.armed_at_s >= delay):
            self._disarm(True, now_s, "Disarmed by auto preflight disarming")
