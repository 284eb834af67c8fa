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
