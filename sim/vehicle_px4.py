"""What the simulated PX4 (:mod:`sim.vehicle`) knows of PX4 itself: its custom flight modes, its parameters, its
stream rates and how it reads an offboard setpoint. Pure data and pure functions; no sockets, no threads.

Sources (PX4-Autopilot): ``src/modules/commander/px4_custom_mode.h`` (mode encoding),
``src/modules/commander/failsafe/failsafe.cpp`` (COM_OBL_RC_ACT), ``src/modules/mavlink/mavlink_main.cpp``
(per-mode stream rates), ``src/modules/mavlink/mavlink_receiver.cpp`` (SET_POSITION_TARGET_* type masks).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

EARTH_RADIUS_M = 6_371_000.0


class FlightMode(NamedTuple):
    """A PX4 flight mode: its name (MAVSDK's spelling where it has one) and its custom main/sub mode."""

    name: str
    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode as PX4 packs ``px4_custom_mode``: main mode in byte 2, sub mode in byte 3."""
        return (self.main << 16) | (self.sub << 24)


# PX4_CUSTOM_MAIN_MODE_* and PX4_CUSTOM_SUB_MODE_AUTO_*
MANUAL = FlightMode("MANUAL", 1)
ALTCTL = FlightMode("ALTCTL", 2)
POSCTL = FlightMode("POSCTL", 3)
AUTO_READY = FlightMode("READY", 4, 1)
TAKEOFF = FlightMode("TAKEOFF", 4, 2)
HOLD = FlightMode("HOLD", 4, 3)  # AUTO/LOITER
MISSION = FlightMode("MISSION", 4, 4)
RTL = FlightMode("RETURN_TO_LAUNCH", 4, 5)
LAND = FlightMode("LAND", 4, 6)
ACRO = FlightMode("ACRO", 5)
OFFBOARD = FlightMode("OFFBOARD", 6)
STABILIZED = FlightMode("STABILIZED", 7)
MODES = (MANUAL, ALTCTL, POSCTL, AUTO_READY, TAKEOFF, HOLD, MISSION, RTL, LAND, ACRO, OFFBOARD, STABILIZED)
STICK_MODES = (MANUAL, ALTCTL, POSCTL, ACRO, STABILIZED)
"""Modes PX4 flies from the sticks: they need RC (here: RC_CHANNELS_OVERRIDE). The sim holds position in them."""
MODE_TEXT = {MANUAL: "Manual", ALTCTL: "Altitude", POSCTL: "Position", AUTO_READY: "Ready", TAKEOFF: "Takeoff",
             HOLD: "Hold", MISSION: "Mission", RTL: "Return", LAND: "Land", ACRO: "Acro", OFFBOARD: "Offboard",
             STABILIZED: "Stabilized"}
"""The names PX4's messages give the modes ("Switching to Offboard is currently not possible")."""


def mode_from_custom(main: int, sub: int) -> FlightMode | None:
    """The mode of a DO_SET_MODE's param2/param3 (None: not a PX4 mode). Sub mode is read only for AUTO."""
    for m in MODES:
        if m.main == main and (main != 4 or m.sub == sub):
            return m
    return None


OFFBOARD_LOSS_ACTIONS = {0: POSCTL, 1: ALTCTL, 2: STABILIZED, 3: RTL, 4: LAND, 5: HOLD, 6: None, 7: None}
"""COM_OBL_RC_ACT (PX4 default 0 = Position) to the mode the failsafe enters; 6 Terminate and 7 Disarm disarm.
The stick modes need RC: without it PX4's fallback chain (Position -> Altitude -> Stabilized -> Hold) ends in Hold,
and so does the sim's."""


@dataclass(frozen=True)
class Param:
    """One PX4 parameter the sim serves: its default, its MAVLink type, and whether PARAM_SET may change it."""

    default: float
    int32: bool = False
    writable: bool = True
    doc: str = ""


PARAMS: dict[str, Param] = {
    "COM_OF_LOSS_T": Param(1.0, doc="s without an offboard setpoint before the offboard-loss failsafe"),
    "COM_OBL_RC_ACT": Param(0, True, doc="offboard-loss action: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, "
                                         "4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    "COM_RC_LOSS_T": Param(0.5, doc="s without RC input before RC is lost"),
    "COM_DISARM_LAND": Param(2.0, doc="s on the ground after landing before auto-disarm (<= 0: never)"),
    "COM_DISARM_PRFLT": Param(10.0, doc="s armed on the ground without taking off before auto-disarm (<= 0: never)"),
    "MIS_TAKEOFF_ALT": Param(2.5, doc="m above home that MAV_CMD_NAV_TAKEOFF climbs to"),
    "NAV_MC_ALT_RAD": Param(0.8, doc="m: takeoff is complete this close to its altitude (then Hold)"),
    "MPC_LAND_SPEED": Param(0.7, doc="m/s descent in Land (the dynamics' vertical limit also applies)"),
    "RTL_RETURN_ALT": Param(60.0, doc="m above home that Return climbs to before flying home"),
    "MAV_SYS_ID": Param(1, True, writable=False),
    "MAV_TYPE": Param(mavlink.MAV_TYPE_QUADROTOR, True, writable=False),
    # Mirrors of the dynamics preset: PX4's names, the simulated vehicle's values; fixed for the run.
    "MPC_XY_VEL_MAX": Param(0.0, writable=False),
    "MPC_Z_VEL_MAX_UP": Param(0.0, writable=False),
    "MPC_Z_VEL_MAX_DN": Param(0.0, writable=False),
    "MPC_XY_P": Param(0.0, writable=False),
    "MPC_Z_P": Param(0.0, writable=False),
    "MPC_TILTMAX_AIR": Param(0.0, writable=False),
}


def dynamics_params(dyn_cfg) -> dict[str, float]:
    """The read-only MPC_* mirrors of a :class:`sim.dynamics.DynamicsConfig`."""
    return {"MPC_XY_VEL_MAX": dyn_cfg.vel_max_xy_m_s, "MPC_Z_VEL_MAX_UP": dyn_cfg.vel_max_z_m_s,
            "MPC_Z_VEL_MAX_DN": dyn_cfg.vel_max_z_m_s, "MPC_XY_P": dyn_cfg.pos_p_xy, "MPC_Z_P": dyn_cfg.pos_p_z,
            "MPC_TILTMAX_AIR": dyn_cfg.tilt_max_deg}


def param_to_wire(value: float, int32: bool) -> float:
    """PARAM_VALUE.param_value: INT32 values go bytewise in the float (PX4's PARAM_ENCODE_BYTEWISE)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0] if int32 else float(value)


def param_from_wire(value: float, int32: bool) -> float:
    return struct.unpack("<i", struct.pack("<f", value))[0] if int32 else float(value)


# Stream rates in Hz, after PX4's mavlink_main.cpp: the API link as its "onboard" mode (ATTITUDE at 50 rather than
# 100 Hz, to spare a 2-core machine), the ground-station link as its "normal" mode.
API_STREAMS_HZ = {"HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "ATTITUDE": 50.0,
                  "ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 30.0, "GLOBAL_POSITION_INT": 50.0,
                  "GPS_RAW_INT": 5.0, "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "ALTITUDE": 10.0,
                  "RC_CHANNELS": 20.0, "VFR_HUD": 10.0, "SYSTEM_TIME": 1.0}
GCS_STREAMS_HZ = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 15.0,
                  "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 1.0, "GLOBAL_POSITION_INT": 5.0,
                  "GPS_RAW_INT": 1.0, "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "ALTITUDE": 1.0,
                  "RC_CHANNELS": 5.0, "VFR_HUD": 4.0, "SYSTEM_TIME": 1.0}
STREAM_IDS = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in API_STREAMS_HZ}

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
"""AUTOPILOT_VERSION.capabilities, the bits PX4 sets (less FTP and terrain, which the sim does not serve)."""
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
"""PX4 v1.15.0 release, packed as PX4 does (major, minor, patch, FIRMWARE_VERSION_TYPE_OFFICIAL)."""


@dataclass(frozen=True)
class Home:
    """Where the local NED origin is on Earth. Default: PX4 SITL's home (Zurich)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0
    """AMSL."""


def ned_to_global(home: Home, pos_ned_m: np.ndarray) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_amsl_m) of a local NED position; flat earth about home (fine over a few km)."""
    lat = home.lat_deg + math.degrees(pos_ned_m[0] / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(pos_ned_m[1] / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    return lat, lon, home.alt_m - float(pos_ned_m[2])


def global_to_ne(home: Home, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """North and east of home (m) of a latitude/longitude; the inverse of :func:`ned_to_global`."""
    n = math.radians(lat_deg - home.lat_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - home.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))
    return n, e


@dataclass(frozen=True)
class Setpoint:
    """An offboard setpoint as the vehicle holds it: NaN where the sender's type_mask ignores a field."""

    stamp_s: float
    """time.monotonic() of its arrival."""
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    yaw_rad: float
    yaw_rate_rad_s: float


def setpoint_from_local_ned(msg, stamp_s: float) -> Setpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED as PX4 reads it; None for a frame PX4 would drop (only LOCAL_NED is read).

    type_mask bits 0-2 ignore x/y/z, 3-5 vx/vy/vz, 6-8 ax/ay/az, 10 yaw, 11 yaw rate (MAVSDK's
    set_position_velocity_acceleration_ned sends 0x800: everything but the yaw rate)."""
    if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
        return None
    return _setpoint(msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz),
                     msg.yaw, msg.yaw_rate, stamp_s)


def setpoint_from_global_int(msg, home: Home, stamp_s: float) -> Setpoint | None:
    """SET_POSITION_TARGET_GLOBAL_INT in GLOBAL_INT (AMSL) or GLOBAL_RELATIVE_ALT_INT (above home) frames."""
    if msg.coordinate_frame == mavlink.MAV_FRAME_GLOBAL_INT:
        down = home.alt_m - msg.alt
    elif msg.coordinate_frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
        down = -msg.alt
    else:
        return None
    n, e = global_to_ne(home, msg.lat_int * 1e-7, msg.lon_int * 1e-7)
    return _setpoint(msg.type_mask, (n, e, down), (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz),
                     msg.yaw, msg.yaw_rate, stamp_s)


def _setpoint(mask: int, pos, vel, acc, yaw: float, yaw_rate: float, stamp_s: float) -> Setpoint:
    def pick(values, first_bit: int) -> np.ndarray:
        return np.array([np.nan if mask & (1 << (first_bit + i)) else float(v) for i, v in enumerate(values)])

    return Setpoint(stamp_s, pick(pos, 0), pick(vel, 3), pick(acc, 6),
                    math.nan if mask & (1 << 10) else float(yaw), math.nan if mask & (1 << 11) else float(yaw_rate))


def setpoint_is_empty(sp: Setpoint) -> bool:
    """Every field ignored: PX4 does not take such a message as offboard control."""
    return bool(np.isnan(sp.pos_ned_m).all() and np.isnan(sp.vel_ned_m_s).all() and np.isnan(sp.acc_ned_m_s2).all()
                and math.isnan(sp.yaw_rad) and math.isnan(sp.yaw_rate_rad_s))


@dataclass(frozen=True)
class VehicleConfig:
    """The simulated PX4's links and surroundings (its motion: a :class:`sim.dynamics.DynamicsConfig`)."""

    api_port: int = 14540
    """UDP port the API (offboard) link sends to: where the MAVSDK client listens."""
    gcs_port: int = 14550
    """UDP port the ground-station link sends to."""
    host: str = "127.0.0.1"
    api_local_port: int = 0
    """Port the API link binds (PX4 SITL: 14580); 0 = any free one."""
    gcs_local_port: int = 0
    """Port the ground-station link binds (PX4 SITL: 18570); 0 = any free one."""
    home: Home = field(default_factory=Home)
    """Where the local NED origin is on Earth."""
    pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Start (and home) position in local NED; its down coordinate is the ground."""
    yaw_rad: float = 0.0
    seed: int = 0
    gps_fix_type: int = mavlink.GPS_FIX_TYPE_3D_FIX
    """GPS_FIX_TYPE_*: NO_FIX 1, 3D_FIX 3, RTK_FLOAT 5, RTK_FIXED 6."""
    satellites: int = 12
    params: dict[str, float] = field(default_factory=dict)
    """Parameter overrides at boot, e.g. {"MIS_TAKEOFF_ALT": 1.0}; an unknown name is an error."""
