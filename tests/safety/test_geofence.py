"""The geofence: which points are inside (cylinder and box, floor and ceiling, about home), which plans it
refuses (and the ones starting outside that only come back), its config, and the gate-then-fence check."""

from __future__ import annotations

import time

import numpy as np
import pytest

from core.config import ConfigError, from_dict
from flightstack.app import Mode
from planner import quintic
from planner.trajectory import Trajectory
from safety.geofence import FencedGate, Geofence, GeofenceConfig

HOME = np.array([2.0, -3.0, -0.5])  # PX4's home is seldom exactly the EKF origin


def line(start: np.ndarray, end: np.ndarray, duration_s: float = 2.0) -> Trajectory:
    """A rest-to-rest quintic from start to end (NED)."""
    z = np.zeros(3)
    head = np.stack([start, z, z], axis=1)  # (3 axes, a0..a2)
    c = quintic.from_head_tail(head, quintic.solve_boundary(head, end, z, z, duration_s))
    return Trajectory.single(0.0, c, duration_s, "test")


def at(north: float, east: float, alt: float) -> np.ndarray:
    return HOME + np.array([north, east, -alt])


def test_cylinder_contains_points_by_radius_floor_and_ceiling_about_home():
    f = Geofence(GeofenceConfig(radius_m=10.0, floor_m=0.5, ceiling_m=5.0), HOME)
    pts = np.array([at(0, 0, 1), at(7, 7, 1), at(8, 7, 1), at(0, 0, 0.4), at(0, 0, 5.1), at(-9.9, 0, 4.9)])
    assert f.contains(pts).tolist() == [True, True, False, False, False, True]
    assert f.outside_m(at(12, 0, 1))[0] == pytest.approx(2.0)
    assert f.contains(at(9.5, 0, 1), margin_m=1.0).tolist() == [False]
    assert not f.contains(np.array([np.nan, 0.0, -1.0]))[0]  # an unknown position is not inside


def test_box_contains_by_half_extents():
    f = Geofence(GeofenceConfig(shape="box", half_extents_m=(10.0, 4.0), floor_m=0.3, ceiling_m=3.0), HOME)
    pts = np.array([at(9.9, 3.9, 1), at(10.1, 0, 1), at(0, -4.1, 1), at(9, 3, 2.9)])
    assert f.contains(pts).tolist() == [True, False, False, True]


def test_a_plan_that_leaves_the_fence_is_refused_and_one_inside_passes():
    f = Geofence(GeofenceConfig(radius_m=10.0, floor_m=0.5, ceiling_m=5.0, margin_m=0.5), HOME)
    inside = line(at(0, 0, 1.5), at(9.0, 0, 1.5))
    assert f.check(inside) is None
    assert f.clamp_or_refuse(inside) == (inside, None)
    out = line(at(0, 0, 1.5), at(9.7, 0, 1.5))  # within the fence but not within its margin
    assert f.check(out) == "geofence"
    assert f.clamp_or_refuse(out) == (None, "geofence")
    assert f.check(line(at(0, 0, 1.5), at(0, 0, 0.8))) == "geofence"  # under floor + margin
    assert f.check(line(at(0, 0, 1.5), at(0, 0, 4.6))) == "geofence"  # over ceiling - margin


def test_a_plan_starting_outside_may_only_come_back():
    f = Geofence(GeofenceConfig(radius_m=10.0, margin_m=0.5), HOME)
    assert f.check(line(at(11, 0, 1.5), at(8, 0, 1.5))) is None  # back inside
    assert f.check(line(at(11, 0, 1.5), at(11, 0, 1.5))) is None  # a hold where it is
    assert f.check(line(at(11, 0, 1.5), at(12, 0, 1.5))) == "geofence"  # farther out


def test_config_is_strict_and_consistent():
    cfg = from_dict(GeofenceConfig, {"shape": "box", "half_extents_m": [50, 20], "action": "rtl"})
    assert cfg.half_extents_m == (50.0, 20.0) and cfg.action == "rtl"
    assert GeofenceConfig().radius_m == 100.0  # on by default, large
    with pytest.raises(ConfigError, match=r"shape: must be one of"):
        from_dict(GeofenceConfig, {"shape": "sphere"})
    with pytest.raises(ConfigError, match=r"action: must be one of"):
        from_dict(GeofenceConfig, {"action": "panic"})
    with pytest.raises(ValueError, match="ceiling_m"):
        GeofenceConfig(floor_m=2.0, ceiling_m=2.2, margin_m=0.2)


class _Gate:
    def __init__(self, reason):
        self.reason, self.calls = reason, 0

    def check(self, plan, obs):
        self.calls += 1
        return self.reason


def test_fenced_gate_gives_the_gates_reason_first_then_the_fences():
    f = Geofence(GeofenceConfig(radius_m=10.0), HOME)
    out = line(at(0, 0, 1.5), at(20, 0, 1.5))
    inside = line(at(0, 0, 1.5), at(2, 0, 1.5))
    assert FencedGate(_Gate("too_fast"), f).check(out, None) == "too_fast"
    assert FencedGate(_Gate(None), f).check(out, None) == "geofence"
    assert FencedGate(_Gate(None), f).check(inside, None) is None


# ---- in flight, against the simulated PX4 (rig: conftest.py) ---------------------------------------------------

def test_a_goal_outside_the_fence_refuses_to_arm(flight_rig):
    rig = flight_rig(geofence={"radius_m": 10.0})  # the rig's goal is 30 m north
    report = rig.join(15.0)
    assert report.outcome == "refused" and report.prearm_refusals == 1
    fs = report.transitions[-1]
    assert (fs.src, fs.dst) == ("ARMING", "FAILSAFE") and fs.cause.startswith("pre-arm: goal outside geofence")
    assert not rig.px4.armed and rig.px4.setpoint_stats()["count"] == 0


def test_plans_leaving_the_fence_do_not_fly_and_a_breach_hands_the_vehicle_to_px4(flight_rig):
    rig = flight_rig()
    app = rig.app
    rig.wait_mode(Mode.PLANNING, 20.0)
    home = np.nan_to_num(app.link.snapshot().home_ned_m)
    rig.in_loop(lambda: app.set_geofence(GeofenceConfig(radius_m=3.0, margin_m=0.2)))
    north: list[float] = []
    t_end = time.monotonic() + 6.0
    while time.monotonic() < t_end:
        north.append(float(rig.px4.truth().pos_ned_m[0] - home[0]))
        time.sleep(0.05)
    assert app.report.fence_refusals >= 2
    assert app.report.fence_refusals <= app.report.gated_steps
    assert 1.0 < max(north) < 3.0, max(north)  # it flew toward the goal and stopped inside the fence
    assert app.report.fence_breaches == 0 and rig.px4.flight_mode == "OFFBOARD"

    inside_now = max(north[-1] - 1.0, 1.0)  # a fence the vehicle is outside of: a breach
    rig.in_loop(lambda: app.set_geofence(GeofenceConfig(radius_m=inside_now, margin_m=0.2, action="land")))
    report = rig.join(10.0)
    fs = rig.causes("FAILSAFE")
    assert len(fs) == 1 and fs[0].startswith("geofence breach:") and fs[0].endswith("; PX4 lands"), fs
    assert report.fence_breaches == 1 and report.outcome == "failsafe"
    modes = [t.new for t in rig.px4.transitions()]
    assert modes[-2:] == ["HOLD", "LAND"], modes  # out of offboard first, then PX4 lands
