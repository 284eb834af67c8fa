"""The simulated PX4 (sim/vehicle.py) over real MAVLink on loopback: a pymavlink client on the API link (as the
companion, system 245 component 191) and one on the ground-station link (as QGC, system 255)."""

from __future__ import annotations

import math
import struct
import threading
import time

import pytest
from pymavlink import mavutil

from sim.presets import load_dynamics_preset
from sim.vehicle import SimPX4
from sim.vehicle_px4 import HOLD, OFFBOARD

M = mavutil.mavlink
NAN = float("nan")


def _client(source_system: int, source_component: int):
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=source_system,
                                      source_component=source_component)
    return conn, conn.port.getsockname()[1]


@pytest.fixture
def rig():
    """(vehicle, api client, gcs client) on free ports; the vehicle is always stopped."""
    api, api_port = _client(245, M.MAV_COMP_ID_ONBOARD_COMPUTER)
    gcs, gcs_port = _client(255, M.MAV_COMP_ID_MISSIONPLANNER)
    px4 = SimPX4(dyn_cfg=load_dynamics_preset("ideal"), api_port=api_port, gcs_port=gcs_port,
                 params={"MIS_TAKEOFF_ALT": 1.0, "COM_OF_LOSS_T": 0.5, "COM_DISARM_LAND": 0.5})
    try:
        px4.start()
        # the clients learn the vehicle's address from its first packet
        assert _wait_msg(api, "HEARTBEAT", timeout=3.0) is not None
        assert _wait_msg(gcs, "HEARTBEAT", timeout=3.0) is not None
        yield px4, api, gcs
    finally:
        px4.stop()
        api.close()
        gcs.close()


def _wait_msg(conn, kind: str, pred=lambda m: True, timeout: float = 2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.05)
        if m is not None and pred(m):
            return m
    return None


def _wait(pred, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def _command(conn, command: int, *params: float, target_system: int = 1, target_component: int = 1):
    p = [*params, *([0.0] * (7 - len(params)))]
    conn.mav.command_long_send(target_system, target_component, command, 0, *p)


def _ack(conn, command: int, timeout: float = 2.0):
    return _wait_msg(conn, "COMMAND_ACK", lambda m: m.command == command, timeout)


def _set_mode(conn, mode) -> None:
    _command(conn, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main, mode.sub)


def _text(conn, fragment: str, timeout: float = 2.0):
    return _wait_msg(conn, "STATUSTEXT", lambda m: fragment in m.text, timeout)


def _collect(conn, duration_s: float) -> list:
    """Every message that arrives in the next ``duration_s``."""
    out, end = [], time.monotonic() + duration_s
    while time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.05)
        if m is not None:
            out.append(m)
    return out


def _ack_and_text(conn, command: int, timeout: float = 1.0):
    """(COMMAND_ACK, [STATUSTEXT texts]) of one command: PX4 says why before it acks."""
    msgs = _collect(conn, timeout)
    acks = [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == command]
    return (acks[0] if acks else None), [m for m in msgs if m.get_type() == "STATUSTEXT"]


def _drain(conn) -> None:
    while conn.recv_match(blocking=False) is not None:
        pass


def test_heartbeat_carries_px4_custom_mode_on_both_links(rig):
    px4, api, gcs = rig
    for conn in (api, gcs):
        hb = _wait_msg(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        assert hb.get_srcSystem() == 1 and hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO/LOITER in px4_custom_mode's bytes 2 and 3
    assert px4.flight_mode == "HOLD" and not px4.armed


def test_arm_takeoff_hold_land_and_auto_disarm(rig):
    px4, api, _ = rig
    _command(api, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert _ack(api, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
    assert _wait_msg(api, "HEARTBEAT", lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    _command(api, M.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, NAN)
    assert _ack(api, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
    assert _wait(lambda: -px4.truth().pos_ned_m[2] > 0.9, 8.0), px4.truth()
    assert _wait(lambda: px4.flight_mode == "HOLD", 2.0)
    assert _wait_msg(api, "EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR) is not None
    _drain(api)  # what is queued is from the climb
    pos = _wait_msg(api, "GLOBAL_POSITION_INT")
    assert 700 < pos.relative_alt < 1300  # mm above home, from the estimate
    _command(api, M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)
    assert _ack(api, M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    assert _wait(lambda: not px4.armed, 6.0), px4.truth()  # landed, then COM_DISARM_LAND
    assert [t.new for t in px4.transitions()][-3:] == ["TAKEOFF", "HOLD", "LAND"]


def test_offboard_is_refused_without_a_setpoint_stream(rig):
    px4, api, _ = rig
    _set_mode(api, OFFBOARD)
    ack, texts = _ack_and_text(api, M.MAV_CMD_DO_SET_MODE)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert [(t.severity, t.text) for t in texts] == [(M.MAV_SEVERITY_CRITICAL,
                                                      "Switching to Offboard is currently not possible")]
    assert px4.flight_mode == "HOLD"


def _stream_setpoints(api, target_ned, duration_s: float, rate_hz: float = 20.0) -> None:
    """MAVSDK's set_position_velocity_acceleration_ned: type_mask 0x800 (all but the yaw rate), LOCAL_NED."""
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        api.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x800, *target_ned,
                                                   0, 0, 0, 0, 0, 0, 0.0, 0.0)
        _drain(api)
        time.sleep(1.0 / rate_hz)


def test_offboard_accepted_with_a_stream_tracks_then_fails_safe_when_it_stops(rig):
    px4, api, _ = rig
    _stream_setpoints(api, (0.0, 0.0, -1.0), 1.2)
    _set_mode(api, OFFBOARD)
    assert _ack(api, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED
    _command(api, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert _ack(api, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
    _stream_setpoints(api, (1.0, 0.5, -1.0), 4.0)
    pos = px4.truth().pos_ned_m
    assert px4.flight_mode == "OFFBOARD" and math.dist(pos, (1.0, 0.5, -1.0)) < 0.25, pos
    stats = px4.setpoint_stats(window_s=2.0)
    assert 12.0 < stats["rate_hz"] < 22.0 and stats["interval_max_s"] < 0.2, stats
    # the stream stops: COM_OF_LOSS_T (0.5 s) later the failsafe; COM_OBL_RC_ACT 0 (Position) without RC -> Hold
    assert _text(api, "Failsafe activated", timeout=2.0) is not None
    failsafe_at = next(t for t, _, text in px4.statustexts() if text.startswith("Failsafe activated"))
    last_setpoint_at = time.monotonic() - px4.setpoint_stats()["last_age_s"]
    assert 0.5 <= failsafe_at - last_setpoint_at < 0.6  # COM_OF_LOSS_T, to the physics tick
    assert px4.flight_mode == "HOLD" and px4.armed
    hb = _wait_msg(api, "HEARTBEAT", lambda m: m.custom_mode == HOLD.custom_mode, timeout=2.0)
    assert hb is not None
    assert px4.transitions()[-1].cause.startswith("failsafe: offboard control lost")


def test_rc_override_from_the_gcs_streams_rc_channels_then_rc_loss(rig):
    _, api, gcs = rig
    chans = [1500, 1600, 1000, 1400, 65535, 0, 65535, 65535]
    end = time.monotonic() + 0.6
    while time.monotonic() < end:
        gcs.mav.rc_channels_override_send(1, 1, *chans)
        time.sleep(0.05)
    rc = _wait_msg(api, "RC_CHANNELS")
    assert (rc.chan1_raw, rc.chan2_raw, rc.chan3_raw, rc.chan4_raw) == (1500, 1600, 1000, 1400)
    assert rc.chan5_raw == rc.chan6_raw == 65535 and rc.chancount == 4 and rc.rssi > 0
    # no more overrides: COM_RC_LOSS_T (0.5 s) later the RC is lost, RC_CHANNELS stop, SYS_STATUS says so
    assert _text(api, "Manual control lost", timeout=2.0) is not None
    sys_status = _wait_msg(api, "SYS_STATUS")
    assert not sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    _drain(api)
    assert _wait_msg(api, "RC_CHANNELS", timeout=0.5) is None


def test_companion_messages_and_gcs_requests_are_forwarded(rig):
    _, api, gcs = rig
    api.mav.statustext_send(M.MAV_SEVERITY_INFO, b"companion says hi")
    api.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    text = _text(gcs, "companion says hi")
    assert text is not None and (text.get_srcSystem(), text.get_srcComponent()) == (245, 191)
    assert _wait_msg(gcs, "HEARTBEAT", lambda m: m.get_srcComponent() == 191) is not None
    gcs.mav.param_request_list_send(1, M.MAV_COMP_ID_ONBOARD_COMPUTER)
    req = _wait_msg(api, "PARAM_REQUEST_LIST")
    assert req is not None and req.target_component == 191 and req.get_srcSystem() == 255
    # ... and the autopilot did not answer a request that was not for it
    assert _wait_msg(gcs, "PARAM_VALUE", lambda m: m.get_srcComponent() == 1, timeout=0.3) is None


def test_commands_for_another_system_or_component_are_not_answered(rig):
    px4, api, gcs = rig
    _command(api, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=42)
    _command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_component=M.MAV_COMP_ID_ONBOARD_COMPUTER)
    on_api, on_gcs = _collect(api, 0.7), _collect(gcs, 0.1)
    assert not [m for m in on_api + on_gcs if m.get_type() == "COMMAND_ACK"]
    fwd = [m for m in on_api if m.get_type() == "COMMAND_LONG"]
    assert [(m.get_srcSystem(), m.target_component) for m in fwd] == [(255, 191)]  # the companion's reached it
    assert not px4.armed


def test_arming_refused_with_the_configured_reason_and_for_a_poor_gps_fix(rig):
    px4, api, _ = rig
    px4.refuse_arming("battery too low")
    _command(api, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    ack, texts = _ack_and_text(api, M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert [(t.severity, t.text) for t in texts] == [(M.MAV_SEVERITY_CRITICAL, "Arming denied: battery too low")]
    px4.refuse_arming(None)
    px4.degrade_gps(M.GPS_FIX_TYPE_NO_FIX)
    assert _wait_msg(api, "GPS_RAW_INT", lambda m: m.fix_type == M.GPS_FIX_TYPE_NO_FIX) is not None
    _command(api, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    ack, texts = _ack_and_text(api, M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert [t.text for t in texts] == ["Arming denied: GPS fix too low"]
    assert not px4.armed


def test_parameters_read_set_and_int32_bytewise(rig):
    px4, api, gcs = rig
    api.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
    v = _wait_msg(api, "PARAM_VALUE", lambda m: m.param_id == "COM_OF_LOSS_T")
    assert v.param_value == pytest.approx(0.5) and v.param_type == M.MAV_PARAM_TYPE_REAL32
    gcs.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 4))[0],
                           M.MAV_PARAM_TYPE_INT32)
    v = _wait_msg(api, "PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT")  # every link hears a change
    assert v.param_type == M.MAV_PARAM_TYPE_INT32 and struct.unpack("<i", struct.pack("<f", v.param_value))[0] == 4
    assert px4.param("COM_OBL_RC_ACT") == 4
    api.mav.param_request_list_send(1, 1)
    names = set()
    while (m := _wait_msg(api, "PARAM_VALUE", timeout=0.3)) is not None:
        names.add(m.param_id)
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX"} <= names


def test_autopilot_version_home_and_message_intervals(rig):
    px4, api, _ = rig
    _command(api, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert _ack(api, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    ver = _wait_msg(api, "AUTOPILOT_VERSION")
    for cap in ("MAVLINK2", "PARAM_FLOAT", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED", "MISSION_INT"):
        assert ver.capabilities & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    _command(api, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert _ack(api, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES).result == M.MAV_RESULT_ACCEPTED
    _command(api, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    home = _wait_msg(api, "HOME_POSITION")
    assert home.latitude == round(px4.cfg.home.lat_deg * 1e7) and home.altitude == round(px4.cfg.home.alt_m * 1e3)
    _command(api, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert _ack(api, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    _drain(api)
    assert _wait_msg(api, "ATTITUDE", timeout=0.3) is None
    assert _wait_msg(api, "ATTITUDE_QUATERNION", timeout=0.3) is not None


def test_stop_is_idempotent_and_leaves_no_threads():
    px4 = SimPX4(api_port=9, gcs_port=9)  # nobody listens: sends are lost, as a vehicle alone would be
    with px4:
        assert any(t.name.startswith("simpx4") for t in threading.enumerate())
        time.sleep(0.1)
    px4.stop()
    assert not any(t.name.startswith("simpx4") for t in threading.enumerate())
    with pytest.raises(RuntimeError, match="cannot restart"):
        px4.start()


def test_a_mavsdk_client_connects_arms_takes_off_and_flies_offboard():
    """MAVSDK 4 (its native asyncio API) is satisfied with the vehicle: the calls control/ makes."""
    import asyncio

    mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio.plugins.action.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw
    from mavsdk.plugins.telemetry import FlightMode

    probe, port = _client(1, 1)  # a free port for MAVSDK to listen on
    probe.close()
    px4 = SimPX4(dyn_cfg=load_dynamics_preset("ideal"), api_port=port, gcs_port=9, params={"MIS_TAKEOFF_ALT": 1.0})

    async def poll(get, pred, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            value = await get()
            if pred(value):
                return value
            await asyncio.sleep(0.05)
        raise AssertionError(f"{get.__name__}: last {value}")

    async def fly() -> None:
        cfg = mavsdk_asyncio.Configuration.create_with_component_type(mavsdk_asyncio.ComponentType.COMPANION_COMPUTER)
        m = mavsdk_asyncio.Mavsdk(cfg)
        try:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await asyncio.wait_for(m.first_autopilot(5.0), 6.0)
            assert system is not None
            tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
            assert await poll(tel.health_all_ok, bool, 5.0)
            home = await tel.home()
            assert home.latitude_deg == pytest.approx(px4.cfg.home.lat_deg)
            await act.set_takeoff_altitude(1.2)
            assert px4.param("MIS_TAKEOFF_ALT") == pytest.approx(1.2)
            await act.arm()
            assert await poll(tel.armed, bool, 2.0)
            await act.takeoff()
            await poll(tel.in_air, bool, 3.0)
            pos = await poll(tel.position, lambda p: p.relative_altitude_m > 1.0, 8.0)
            assert pos.latitude_deg == pytest.approx(px4.cfg.home.lat_deg, abs=1e-5)
            await off.set_position_velocity_acceleration_ned(PositionNedYaw(1.0, 0.0, -1.2, 0.0),
                                                             VelocityNedYaw(0.0, 0.0, 0.0, 0.0),
                                                             AccelerationNed(0.0, 0.0, 0.0))
            await asyncio.sleep(1.2)  # the stream PX4 wants before the switch
            await off.start()
            await poll(tel.flight_mode, lambda f: int(f) == int(FlightMode.OFFBOARD), 2.0)  # an int, here
            await asyncio.sleep(2.0)
            assert px4.truth().pos_ned_m[0] > 0.7 and px4.setpoint_stats(1.0)["rate_hz"] > 15
            await off.stop()
            assert px4.flight_mode == "HOLD"
            await act.land()
        finally:
            m.destroy()

    with px4:
        asyncio.run(asyncio.wait_for(fly(), 30.0))
