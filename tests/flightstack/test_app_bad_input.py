"""The application against bad input: no vehicle on the port, a vehicle that refuses to arm, operator commands
from a system that is not the ground station, and a START whose goal is no place on Earth. Each leaves the vehicle
safe and says why. Rig: tests/flightstack/conftest.py."""

from __future__ import annotations

import asyncio
import math
import socket
import time

from pymavlink import mavutil

from flightstack.app import FlightApp, Mode
from flightstack.onboard_config import LinkConfig, OnboardConfig, PlannerStageConfig
from planner.straight import StraightPlanner

M = mavutil.mavlink
START, ABORT, LAND = 31010, 31011, 31012


def test_unreachable_vehicle_ends_the_run_naming_the_address():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a free port: nobody sends to it
        s.bind(("127.0.0.1", 0))
        url = f"udpin://127.0.0.1:{s.getsockname()[1]}"
    cfg = OnboardConfig(link=LinkConfig(url=url, connect_timeout_s=1.0),
                        planner=PlannerStageConfig(planner="straight"))
    app = FlightApp(cfg, planner=StraightPlanner())
    t0 = time.monotonic()
    report = asyncio.run(asyncio.wait_for(app.run(), 10.0))
    took = time.monotonic() - t0
    assert report.outcome == "error" and url in report.error, report.error
    assert "LinkError" in report.error and "no vehicle" in report.error
    assert took < cfg.link.connect_timeout_s + 2.0, f"{took:.1f} s"
    assert [t.dst for t in report.transitions] == []  # never CONNECTED


def test_arming_refused_fails_safe_with_the_vehicles_reason(app_rig):
    rig = app_rig()
    rig.px4.refuse_arming("test reason")
    n = rig.command(START)
    assert rig.ack(START, n).result == M.MAV_RESULT_ACCEPTED  # the start is taken; the vehicle refuses the arming
    report = rig.join(10.0)  # a refusal ends the run even when the application would wait for the next START
    fs = report.transitions[-1]
    assert (fs.src, fs.dst) == ("ARMING", "FAILSAFE") and "test reason" in fs.cause, fs
    assert report.outcome == "refused"
    assert not rig.px4.armed
    assert rig.text("arming refused", n) is not None
    assert any("test reason" in text for _, _, text in rig.px4.statustexts())


def test_commands_from_another_system_are_denied_and_do_nothing(app_rig):
    rig = app_rig()
    for cmd in (START, ABORT, LAND):
        n = rig.command(cmd, sysid=77)
        ack = rig.ack(cmd, n, sysid=77)
        assert ack is not None and ack.result == M.MAV_RESULT_DENIED, cmd
    assert rig.text("from system 77 ignored", n) is not None
    time.sleep(1.0)
    assert rig.app.mode is Mode.READY and not rig.px4.armed
    assert [t.dst for t in rig.app.report.transitions] == ["CONNECTED", "READY"]

    n = rig.command(START)  # the ground station's own START still works
    assert rig.ack(START, n).result == M.MAV_RESULT_ACCEPTED
    rig.wait(lambda: any(t.dst == "ARMING" for t in rig.app.report.transitions), 3.0, "ARMING")


def test_start_with_a_goal_off_the_earth_is_denied(app_rig):
    rig = app_rig()
    goal = rig.app.goal_ned.copy()  # the rig's goal, set at READY
    for lat, lon in ((math.nan, 8.5), (91.0, 8.5), (47.4, math.inf)):  # MAVSDK passes NaN and inf on as null
        n = rig.command(START, 0, 0, 0, 0, lat, lon)
        ack = rig.ack(START, n)
        assert ack is not None and ack.result == M.MAV_RESULT_DENIED, (lat, lon)
        assert rig.text("start refused: bad goal lat/lon", n) is not None
    assert rig.app.mode is Mode.READY and not rig.px4.armed
    assert (rig.app.goal_ned == goal).all()

    n = rig.command(START, 0, 0, 0, 0, math.nan, math.nan)  # MAVLink's "not given": the goal already set
    assert rig.ack(START, n).result == M.MAV_RESULT_ACCEPTED
    rig.wait(lambda: any(t.dst == "ARMING" for t in rig.app.report.transitions), 3.0, "ARMING")
    assert (rig.app.goal_ned == goal).all()
