"""The application as QGroundControl sees it, over the simulated PX4's ground-station link (forwarded to the
companion and back): the companion's parameters (listed, set, refused with a reason) and the operator commands
MAV_CMD_USER_1..3 (start, abort-hold, land) with their COMMAND_ACKs. Rig: tests/flightstack/conftest.py."""

from __future__ import annotations

import math
import time

import numpy as np
from pymavlink import mavutil

from control.geo import ned_to_point
from control.params import COMPANION_COMPONENT_ID
from flightstack.app import Mode

M = mavutil.mavlink
START, ABORT, LAND = 31010, 31011, 31012
NAMES = ("FS_RTG", "FS_RTG_SRC", "FS_RTG_CHAN", "FS_SPEED_MAX")


def _param_echo(rig, name, since, pred=lambda v: True, timeout_s=3.0):
    """The companion's PARAM_VALUE for ``name`` (since ``since``) whose decoded value satisfies ``pred``."""
    return rig.wait_msg("PARAM_VALUE", lambda m: m.param_id == name and m.get_srcComponent() == COMPANION_COMPONENT_ID
                        and pred(rig.param_value(m)), timeout_s, since)


def test_param_request_list_lists_the_companion_parameters(app_rig):
    rig = app_rig()
    n = rig.mark()
    rig.gcs.mav.param_request_list_send(1, COMPANION_COMPONENT_ID)

    def listed():
        return {m.param_id: m for m in rig.messages("PARAM_VALUE", n) if m.get_srcComponent() == COMPANION_COMPONENT_ID}

    rig.wait(lambda: set(listed()) == set(NAMES), 5.0, f"PARAM_VALUEs of {NAMES}")
    got = listed()
    assert all(m.get_srcSystem() == 1 and m.param_count == len(NAMES) for m in got.values())
    assert {k: rig.param_value(m) for k, m in got.items()} == {
        "FS_RTG": rig.planner.knob.default, "FS_RTG_SRC": 0.0, "FS_RTG_CHAN": 6.0,
        "FS_SPEED_MAX": np.float32(1.2)}
    assert got["FS_RTG"].param_type == M.MAV_PARAM_TYPE_REAL32
    assert got["FS_RTG_SRC"].param_type == got["FS_RTG_CHAN"].param_type == M.MAV_PARAM_TYPE_INT32


def test_fs_rtg_set_reaches_the_planner_within_one_plan_cycle(app_rig):
    rig = app_rig(mission={"autostart": True})
    rig.wait_mode(Mode.PLANNING, 20.0)
    rig.wait(lambda: rig.app.report.rtg, 2.0, "the first RTG applied")
    assert rig.planner.rtg_calls[-1][1] == rig.planner.knob.default and rig.app.report.rtg[-1][2] == "param"
    sent = time.monotonic()
    n = rig.param_set("FS_RTG", 6.5)
    cycle_s = 1.0 / rig.cfg.planner.rate_hz
    rig.wait(lambda: rig.planner.rtg_calls[-1][1] == 6.5, cycle_s + 1.0, "the planner at RTG 6.5")
    applied = next(t for t, r in reversed(rig.planner.rtg_calls) if r == 6.5)
    assert applied - sent < cycle_s + 0.5, f"RTG applied {applied - sent:.2f} s after the PARAM_SET"
    assert rig.app.report.rtg[-1][1:] == (6.5, "param")
    assert rig.app.params["FS_RTG"] == 6.5
    assert _param_echo(rig, "FS_RTG", n, lambda v: v == 6.5) is not None
    assert rig.app.mode is Mode.PLANNING


def test_out_of_range_values_are_refused_with_the_reason(app_rig):
    rig = app_rig()
    n = rig.param_set("FS_RTG", 99.0)
    text = rig.text("FS_RTG 99 out of [2, 8]", n)
    assert text is not None and text.severity == M.MAV_SEVERITY_WARNING
    # MAVSDK echoes the value it stored (99) before the application sees it; the restore follows it
    assert _param_echo(rig, "FS_RTG", n, lambda v: v == 5.0) is not None
    assert rig.app.params["FS_RTG"] == 5.0

    n = rig.param_set("FS_RTG_SRC", 7, M.MAV_PARAM_TYPE_INT32)
    assert rig.text("FS_RTG_SRC 7 out of [0, 1]", n) is not None
    assert _param_echo(rig, "FS_RTG_SRC", n, lambda v: v == 0.0) is not None
    assert rig.app.params["FS_RTG_SRC"] == 0


def test_malformed_values_are_refused(app_rig):
    rig = app_rig()
    n = rig.param_set("FS_RTG", math.nan)
    assert rig.text("FS_RTG: nan refused (not finite)", n) is not None
    assert _param_echo(rig, "FS_RTG", n, lambda v: v == 5.0) is not None
    assert rig.app.params["FS_RTG"] == 5.0

    # a REAL32 value for an INT32 parameter (MAVSDK's ParamServer drops it unsaid; the application answers it)
    for name, value, old in (("FS_RTG_SRC", 0.5, 0.0), ("FS_RTG_CHAN", 6.5, 6.0)):
        n = rig.param_set(name, value, M.MAV_PARAM_TYPE_REAL32)
        assert rig.text(f"{name}: refused (not INT32)", n) is not None
        assert _param_echo(rig, name, n, lambda v, old=old: v == old) is not None
    assert rig.app.params["FS_RTG_SRC"] == 0 and rig.app.params["FS_RTG_CHAN"] == 6 and rig.app.knob.channel == 6
    # and an INT32 for a REAL32 one
    n = rig.param_set("FS_RTG", 6, M.MAV_PARAM_TYPE_INT32)
    assert rig.text("FS_RTG: refused (not REAL32)", n) is not None
    assert _param_echo(rig, "FS_RTG", n, lambda v: v == 5.0) is not None
    assert rig.app.params["FS_RTG"] == 5.0
    n = rig.mark()
    rig.gcs.mav.param_request_read_send(1, COMPANION_COMPONENT_ID, b"FS_RTG_SRC", -1)
    assert _param_echo(rig, "FS_RTG_SRC", n, lambda v: v == 0.0) is not None


def test_operator_start_abort_hold_and_land(app_rig):
    rig = app_rig()
    px4 = rig.px4

    # commands the mission does not allow now are denied, with the reason as a status text
    n = rig.command(ABORT)
    assert rig.ack(ABORT, n).result == M.MAV_RESULT_DENIED
    assert rig.text("nothing to abort in READY", n) is not None
    n = rig.command(LAND)
    assert rig.ack(LAND, n).result == M.MAV_RESULT_DENIED
    assert rig.app.mode is Mode.READY and not px4.armed

    # START with the goal as lat/lon (param5/6): 20 m north-east of where the vehicle stands
    s = rig.app.link.snapshot()
    goal = ned_to_point(s.pos_ned_m + np.array([20.0, 20.0, 0.0]), s.home)
    n = rig.command(START, 0, 0, 0, 0, goal.lat_deg, goal.lon_deg)
    assert rig.ack(START, n).result == M.MAV_RESULT_ACCEPTED
    rig.wait_mode(Mode.PLANNING, 20.0)
    assert px4.armed and px4.flight_mode == "OFFBOARD"
    np.testing.assert_allclose(rig.app.goal_ned[:2], s.pos_ned_m[:2] + 20.0, atol=1.0)  # float32 lat/lon

    n = rig.command(START)
    assert rig.ack(START, n).result == M.MAV_RESULT_DENIED  # already flying

    n = rig.command(ABORT)
    assert rig.ack(ABORT, n).result == M.MAV_RESULT_ACCEPTED
    rig.wait_mode(Mode.HOLD, 2.0)
    assert rig.app.report.transitions[-1].cause == "operator: abort"
    time.sleep(1.5)  # an abort holds in offboard until the operator lands it: the vehicle comes to rest there
    held = px4.truth()
    assert rig.app.mode is Mode.HOLD and px4.flight_mode == "OFFBOARD" and px4.armed
    assert float(np.linalg.norm(held.vel_ned_m_s)) < 0.3, held.vel_ned_m_s

    n = rig.command(LAND)
    assert rig.ack(LAND, n).result == M.MAV_RESULT_ACCEPTED
    rig.wait_mode(Mode.LANDING, 3.0)
    rig.wait_mode(Mode.DONE, 20.0)
    rig.wait(lambda: not px4.armed, 5.0, "the vehicle disarmed after landing")
    path = [(t.dst, t.cause) for t in rig.app.report.transitions]
    assert [d for d, _ in path] == ["CONNECTED", "READY", "ARMING", "TAKEOFF", "PLANNING", "HOLD", "LANDING", "DONE"]
    assert path[-2] == ("LANDING", "operator: land")
    assert rig.app.report.outcome == "aborted"
