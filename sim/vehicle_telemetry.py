"""The simulated PX4's telemetry: each streamed MAVLink message built from one snapshot of the vehicle.

Positions and velocities come from the estimate (what PX4's EKF would report), never from the truth. Roll and pitch
are not simulated by the dynamics; they are the tilt the horizontal acceleration needs (level flight at zero
acceleration), which is what a planner would see of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim.dynamics import G_M_S2, VehicleState
from sim.vehicle_px4 import CAPABILITIES, FLIGHT_SW_VERSION, FlightMode, Home, ned_to_global

U16_UNUSED = 65535
BATTERY_CELLS = 4
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)
"""Sensors the simulated vehicle always has, healthy. GPS, RC and the pre-arm check are added by state."""


@dataclass(frozen=True)
class GpsState:
    fix_type: int = mavlink.GPS_FIX_TYPE_3D_FIX
    """GPS_FIX_TYPE_*: NO_FIX 1, 3D_FIX 3, RTK_FLOAT 5, RTK_FIXED 6."""
    satellites: int = 12
    eph_m: float = 0.7
    """Horizontal position accuracy (1 sigma); GPS_RAW_INT carries it as HDOP x 100 and h_acc."""
    epv_m: float = 1.0


@dataclass(frozen=True)
class Snapshot:
    """The vehicle as the telemetry of one tick reports it."""

    time_boot_ms: int
    est: VehicleState
    armed: bool
    mode: FlightMode
    landed_state: int
    """MAV_LANDED_STATE_*."""
    gps: GpsState
    battery_remaining: float
    """0..1."""
    rc_channels: tuple[int, ...] | None
    """18 PWM values (UINT16_MAX: unused), None while there is no RC."""
    prearm_ok: bool
    home: Home
    home_ned_m: np.ndarray
    unix_time_us: int


def _i(x: float) -> int:
    """Round to the nearest integer (numpy scalars included) for MAVLink's integer fields."""
    return round(float(x))


def _euler(s: Snapshot) -> tuple[float, float, float]:
    a, yaw = s.est.acc_ned_m_s2, s.est.yaw_rad
    fwd = math.cos(yaw) * a[0] + math.sin(yaw) * a[1]
    right = -math.sin(yaw) * a[0] + math.cos(yaw) * a[1]
    return math.atan2(right, G_M_S2), -math.atan2(fwd, G_M_S2), yaw


def _quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy]


def heartbeat(s: Snapshot):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if s.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if s.mode.main in (4, 6):  # AUTO and OFFBOARD, as PX4 flags them
        base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    else:
        base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    state = mavlink.MAV_STATE_ACTIVE if s.armed else mavlink.MAV_STATE_STANDBY
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                             s.mode.custom_mode, state, 3)


def sys_status(s: Snapshot):
    gps_ok = s.gps.fix_type >= mavlink.GPS_FIX_TYPE_3D_FIX
    present = SENSORS | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER \
        | mavlink.MAV_SYS_STATUS_PREARM_CHECK
    health = SENSORS | (mavlink.MAV_SYS_STATUS_SENSOR_GPS if gps_ok else 0) \
        | (mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER if s.rc_channels is not None else 0) \
        | (mavlink.MAV_SYS_STATUS_PREARM_CHECK if s.prearm_ok else 0)
    mv, ca, pct = _battery(s)
    return mavlink.MAVLink_sys_status_message(present, present, health, 250, mv, ca, pct, 0, 0, 0, 0, 0, 0)


def _battery(s: Snapshot) -> tuple[int, int, int]:
    """(pack mV, current cA, percent): a 4S pack, 10 A while armed."""
    cell_v = 3.5 + 0.7 * s.battery_remaining
    return int(BATTERY_CELLS * cell_v * 1000), 1000 if s.armed else 50, _i(100 * s.battery_remaining)


def battery_status(s: Snapshot):
    mv, ca, pct = _battery(s)
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, [mv] + [U16_UNUSED] * 9, ca,
        -1, -1, pct)


def extended_sys_state(s: Snapshot):
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_MC, s.landed_state)


def attitude(s: Snapshot):
    roll, pitch, yaw = _euler(s)
    return mavlink.MAVLink_attitude_message(s.time_boot_ms, roll, pitch, yaw, 0.0, 0.0, 0.0)


def attitude_quaternion(s: Snapshot):
    return mavlink.MAVLink_attitude_quaternion_message(s.time_boot_ms, *_quaternion(*_euler(s)), 0.0, 0.0, 0.0,
                                                       [0.0, 0.0, 0.0, 0.0])


def local_position_ned(s: Snapshot):
    p, v = s.est.pos_ned_m, s.est.vel_ned_m_s
    return mavlink.MAVLink_local_position_ned_message(s.time_boot_ms, *map(float, p), *map(float, v))


def global_position_int(s: Snapshot):
    lat, lon, alt = ned_to_global(s.home, s.est.pos_ned_m)
    v = s.est.vel_ned_m_s
    rel_mm = _i((s.home_ned_m[2] - s.est.pos_ned_m[2]) * 1000)
    hdg = _i(math.degrees(s.est.yaw_rad) * 100) % 36000
    return mavlink.MAVLink_global_position_int_message(
        s.time_boot_ms, _i(lat * 1e7), _i(lon * 1e7), _i(alt * 1000), rel_mm,
        _i(v[0] * 100), _i(v[1] * 100), _i(v[2] * 100), hdg)


def gps_raw_int(s: Snapshot):
    g = s.gps
    lat, lon, alt = ned_to_global(s.home, s.est.pos_ned_m)
    v = s.est.vel_ned_m_s
    speed = float(np.hypot(v[0], v[1]))
    cog = _i(math.degrees(math.atan2(v[1], v[0])) * 100) % 36000 if speed > 0.2 else U16_UNUSED
    has_fix = g.fix_type >= mavlink.GPS_FIX_TYPE_2D_FIX
    return mavlink.MAVLink_gps_raw_int_message(
        s.time_boot_ms * 1000, g.fix_type, _i(lat * 1e7) if has_fix else 0,
        _i(lon * 1e7) if has_fix else 0, _i(alt * 1000) if has_fix else 0,
        min(int(g.eph_m * 100), U16_UNUSED - 1), min(int(g.epv_m * 100), U16_UNUSED - 1), int(speed * 100), cog,
        g.satellites, _i(alt * 1000), int(g.eph_m * 1000), int(g.epv_m * 1000), 300, 0)


def home_position(s: Snapshot):
    lat, lon, alt = ned_to_global(s.home, s.home_ned_m)
    h = s.home_ned_m
    return mavlink.MAVLink_home_position_message(
        _i(lat * 1e7), _i(lon * 1e7), _i(alt * 1000), float(h[0]), float(h[1]), float(h[2]),
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_boot_ms * 1000)


def altitude(s: Snapshot):
    _, _, amsl = ned_to_global(s.home, s.est.pos_ned_m)
    rel = float(s.home_ned_m[2] - s.est.pos_ned_m[2])
    return mavlink.MAVLink_altitude_message(s.time_boot_ms * 1000, amsl, amsl, -float(s.est.pos_ned_m[2]), rel,
                                            float("nan"), rel)


def vfr_hud(s: Snapshot):
    v = s.est.vel_ned_m_s
    speed = float(np.hypot(v[0], v[1]))
    _, _, amsl = ned_to_global(s.home, s.est.pos_ned_m)
    hdg = _i(math.degrees(s.est.yaw_rad)) % 360
    return mavlink.MAVLink_vfr_hud_message(speed, speed, hdg, 50 if s.armed else 0, amsl, -float(v[2]))


def rc_channels(s: Snapshot):
    """None while there is no RC: PX4 sends RC_CHANNELS only for new RC input, so on RC loss they stop."""
    if s.rc_channels is None:
        return None
    used = [i for i, c in enumerate(s.rc_channels) if c != U16_UNUSED]
    return mavlink.MAVLink_rc_channels_message(s.time_boot_ms, max(used) + 1 if used else 0, *s.rc_channels, 254)


def system_time(s: Snapshot):
    return mavlink.MAVLink_system_time_message(s.unix_time_us, s.time_boot_ms)


def autopilot_version(uid: int):
    return mavlink.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                     [0] * 8, 0, 0, uid)


BUILDERS = {"HEARTBEAT": heartbeat, "SYS_STATUS": sys_status, "EXTENDED_SYS_STATE": extended_sys_state,
            "ATTITUDE": attitude, "ATTITUDE_QUATERNION": attitude_quaternion,
            "LOCAL_POSITION_NED": local_position_ned, "GLOBAL_POSITION_INT": global_position_int,
            "GPS_RAW_INT": gps_raw_int, "HOME_POSITION": home_position, "BATTERY_STATUS": battery_status,
            "ALTITUDE": altitude, "RC_CHANNELS": rc_channels, "VFR_HUD": vfr_hud, "SYSTEM_TIME": system_time}
"""Stream name -> builder of its message from a :class:`Snapshot` (None: nothing to send this time)."""
