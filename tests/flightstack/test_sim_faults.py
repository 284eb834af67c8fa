"""Fault injection's pieces that need no flight: the NAME@T form, the faulty planner's outputs."""

import numpy as np
import pytest

from flightstack.sim_faults import FAULTS, FaultyPlanner, parse_fault
from planner.observation import ObservationConfig, build_observation
from planner.protocol import plan_result
from planner.trajectory import Trajectory


def test_parse_fault_takes_name_at_time_and_names_what_is_wrong():
    f = parse_fault("camera-stall@12.5")
    assert (f.name, f.at_s) == ("camera-stall", 12.5) and f.spec.bound_s == FAULTS["camera-stall"].bound_s
    for bad, message in [("camera-melt@3", "unknown fault 'camera-melt'"), ("sigterm", "NAME@T"),
                         ("sigterm@-1", "NAME@T"), ("sigterm@x", "NAME@T")]:
        with pytest.raises(ValueError, match=message):
            parse_fault(bad)


class _Calm:
    def reset(self, goal):
        pass

    def plan(self, obs):
        return plan_result(Trajectory.hold(obs.stamp_s, obs.pos_ned_m), "calm")


def _obs():
    cfg = ObservationConfig()
    o_map = np.zeros(tuple(cfg.shape), np.uint8)
    o_map[70, 50, :] = 1  # one pillar cell 2 m north of the window's centre
    origin = np.array([-5.0, -5.0, -2.0])
    return build_observation(1.0, o_map, origin, np.array([0.0, 0.0, -1.5]), np.zeros(3), np.zeros(3),
                             np.array([10.0, 0.0, -1.5]), cfg, 0.0)


@pytest.mark.parametrize("mode", ["planner-crash", "planner-nan", "planner-bad"])
def test_the_faulty_planner_is_calm_until_armed_then_bad(mode):
    p = FaultyPlanner(_Calm(), mode)
    obs = _obs()
    assert p.plan(obs).trajectory.planner == "hold" and p.bad_outputs == 0
    p.active = True
    if mode == "planner-crash":
        with pytest.raises(RuntimeError, match="injected"):
            p.plan(obs)
    elif mode == "planner-nan":
        assert not p.plan(obs).trajectory.is_finite()
    else:
        traj = p.plan(obs).trajectory
        way = traj.sample(obs.stamp_s + 1.0)[0] - obs.pos_ned_m
        assert way[0] > 0.9 and abs(way[1]) < 0.1  # straight at the pillar, north
    assert p.bad_outputs == 1 and p.first_bad_s is not None


def test_a_camera_stall_then_a_fence_breach_each_reach_their_safe_state_within_the_bound():
    """One flight of the whole stack over MAVLink (the injector's thread times each fault): the stalled camera holds
    within the depth limit, and a fence breach while held leaves offboard for PX4 Hold."""
    from flightstack.reliability import fly_faults, short_sim_config
    from flightstack.sim_faults import Fault
    from learning.settings import load_perception_config, load_sim_config

    sim, perc = short_sim_config(load_sim_config()), load_perception_config()
    summary = fly_faults("dt", (Fault("camera-stall", 9.0), Fault("geofence-breach", 12.0)), 1000, sim, perc)
    by_name = {f["fault"]: f for f in summary["faults"]}
    stall, fence = by_name["camera-stall"], by_name["geofence-breach"]
    assert stall["held"] and 0.0 < stall["time_to_safe_s"] <= FAULTS["camera-stall"].bound_s
    assert fence["held"] and fence["vehicle_mode_after"] == "HOLD" and fence["mode_after"] == "FAILSAFE"
    assert not summary["collided"]
