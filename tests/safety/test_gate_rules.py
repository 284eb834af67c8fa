"""The gate's edges (safety/gate.py): which rules run for which config, limits met exactly, the camera's bearing
across ±180°, the speed rule over the plan's first second, and the verdict cache of one plan step."""

from __future__ import annotations

import numpy as np
import pytest

import safety.gate as gate_module
from planner import quintic
from planner.observation import ObservationConfig, build_observation
from planner.trajectory import Trajectory
from safety.gate import Gate, GateConfig

OBS_CFG = ObservationConfig()
ORIGIN = np.array([-3.9, -3.9, -1.9])
GOAL = np.array([20.0, 1.0, -1.5])
POS = np.array([1.0, 1.0, -1.5])
OFF = GateConfig(min_clearance_m=0.0, unseen_clearance_m=0.0, view_half_angle_deg=0.0)
"""Every map rule off: speed and altitude only."""


def observe(o_map=None, known=None, yaw=None, stamp=0.0, pos=POS, vel=(0.0, 0.0, 0.0)):
    o_map = np.zeros(OBS_CFG.shape, np.uint8) if o_map is None else o_map
    return build_observation(stamp, o_map, ORIGIN, np.asarray(pos, float), np.asarray(vel, float), np.zeros(3),
                             GOAL, OBS_CFG, yaw, known)


def plan(vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), pos=POS, stamp=0.0, duration=2.0) -> Trajectory:
    head = quintic.head_from_state(np.asarray(pos, float), np.asarray(vel, float), np.asarray(acc, float))
    return Trajectory.single(stamp, quintic.from_head_tail(head, np.zeros((3, 3))), duration, "test")


def blocked_at_start() -> np.ndarray:
    """A map with the vehicle's own cell (and around it) occupied."""
    o_map = np.zeros(OBS_CFG.shape, np.uint8)
    i, j = ((POS - ORIGIN)[:2] / OBS_CFG.res_m).astype(int)
    o_map[i - 3:i + 4, j - 3:j + 4, :] = 1
    return o_map


def test_with_every_map_rule_off_only_speed_and_altitude_are_judged():
    inside = observe(blocked_at_start())
    assert Gate(OFF).check(plan(), inside) is None  # inside an obstacle, yet no rule looks at the map
    assert Gate(GateConfig(min_clearance_m=0.5, unseen_clearance_m=0.0, view_half_angle_deg=0.0)).check(
        plan(), inside) == "unsafe"  # a clearance rule alone runs (and a margin under 1 m counts)
    assert Gate(GateConfig(min_clearance_m=0.0, unseen_clearance_m=0.0, view_half_angle_deg=0.0)).check(
        plan(), observe(blocked_at_start())) is None


def test_the_unseen_rule_runs_alone_and_with_a_margin_under_a_metre():
    known = np.ones(OBS_CFG.shape, bool)
    i = int((POS[0] + 0.8 - ORIGIN[0]) / OBS_CFG.res_m)
    known[i:, :, :] = False  # never observed from 0.8 m north on: a plan north goes into it
    obs = observe(known=known)
    cfg = GateConfig(min_clearance_m=0.0, unseen_clearance_m=0.5, view_half_angle_deg=0.0)
    assert Gate(cfg).check(plan((1.0, 0.0, 0.0)), obs) == "unseen"
    assert Gate(OFF).check(plan((1.0, 0.0, 0.0)), obs) is None


def test_the_view_rule_runs_for_any_angle_above_zero_and_only_with_a_heading():
    cfg = GateConfig(min_clearance_m=0.0, unseen_clearance_m=0.0, view_half_angle_deg=0.5, yaw_rate_deg_s=0.0)
    sideways = plan((0.0, 1.0, 0.0))  # east, while the camera looks north
    assert Gate(cfg).check(sideways, observe(yaw=0.0)) == "unseen"
    assert Gate(cfg).check(plan((1.0, 0.0, 0.0)), observe(yaw=0.0)) is None  # straight ahead
    assert Gate(cfg).check(sideways, observe(yaw=None)) is None  # heading unknown: the rule cannot judge


def test_the_bearing_wraps_across_south():
    cfg = GateConfig(min_clearance_m=0.0, unseen_clearance_m=0.0, view_half_angle_deg=10.0, yaw_rate_deg_s=0.0)
    south_by_west = plan((-1.0, -0.05, 0.0))  # bearing about -177°
    assert Gate(cfg).check(south_by_west, observe(yaw=np.radians(179.0))) is None  # 4° off across ±180°
    assert Gate(cfg).check(south_by_west, observe(yaw=np.radians(150.0))) == "unseen"


def test_the_view_rule_measures_from_where_the_plan_starts_and_passes_a_plan_that_stays_put():
    cfg = GateConfig(min_clearance_m=0.0, unseen_clearance_m=0.0, view_half_angle_deg=10.0, yaw_rate_deg_s=0.0,
                     view_free_m=0.05)
    ahead = plan((1.2, 0.0, 0.0))  # its points are ~0.1 m apart: from its second point, its first lies behind
    assert Gate(cfg).check(ahead, observe(yaw=0.0)) is None
    assert Gate(cfg).check(plan(), observe(yaw=np.pi / 2)) is None  # no point leaves view_free_m: nothing to see


def test_limits_met_exactly_pass():
    obs = observe()
    assert Gate(OFF).check(plan((1.2, 0.0, 0.0)), obs) is None  # exactly the speed limit
    assert Gate(OFF).check(plan((1.2000001, 0.0, 0.0)), obs) == "too_fast"
    climb = plan(vel=(0.0, 0.0, -0.25))  # 0.25 m up after the 1 s checked
    band = {"min_clearance_m": 0.0, "unseen_clearance_m": 0.0, "view_half_angle_deg": 0.0, "check_s": 1.0}
    assert Gate(GateConfig(max_vertical_m=0.25, **band)).check(climb, obs) is None  # exactly the band
    assert Gate(GateConfig(max_vertical_m=0.24, **band)).check(climb, obs) == "vertical"


def test_the_speed_rule_covers_the_plans_first_moments():
    braking = plan((2.0, 0.0, 0.0), acc=(-2.0, 0.0, 0.0))  # 2 m/s at its start, at rest by 1 s
    assert Gate(OFF).check(braking, observe()) == "too_fast"


def test_a_verdict_is_remembered_for_the_same_plan_and_view_within_one_step(monkeypatch):
    calls = []
    real = gate_module.why_withheld

    def counted(*args):
        calls.append(args[0])
        return real(*args)

    monkeypatch.setattr(gate_module, "why_withheld", counted)
    g = Gate(OFF)
    p, fast = plan(), plan((2.0, 0.0, 0.0))
    obs = observe()
    assert g.check(p, obs) is None and g.check(p, obs) is None and len(calls) == 1  # asked once
    assert g.check(fast, obs) == "too_fast" and g.check(fast, obs) == "too_fast" and len(calls) == 2
    assert g.check(p, obs) is None and len(calls) == 2  # both remembered in the same step
    other_known = observe(known=np.ones(OBS_CFG.shape, bool))
    assert g.check(p, other_known) is None and len(calls) == 3  # another map layer: judged again
    assert g.check(p, observe(stamp=0.5)) is None and len(calls) == 4  # a new step forgets the old verdicts
    assert g.check(p, observe(stamp=0.5)) is None and len(calls) == 5  # (a new observation object is a new key)


@pytest.mark.parametrize("stamp", [0.0, 3.0])
def test_a_new_gate_judges_its_first_plan(stamp):
    assert Gate(OFF).check(plan((2.0, 0.0, 0.0), stamp=stamp), observe(stamp=stamp)) == "too_fast"


def _near_wall() -> tuple[np.ndarray, float]:
    """A wall 0.25 m north of POS (closer than the 0.3 m margin): the map and POS's clearance on it."""
    from planner.localgrid import LocalGrid

    o_map = np.zeros(OBS_CFG.shape, np.uint8)
    i = round((POS[0] + 0.25 - ORIGIN[0]) / OBS_CFG.res_m)
    o_map[i:i + 3, :, :] = 1
    d0 = float(LocalGrid.from_observation(observe(o_map)).distance(POS[None, :2])[0])
    return o_map, d0


CLEAR_ONLY = GateConfig(unseen_clearance_m=0.0, view_half_angle_deg=0.0)


def test_from_closer_than_the_margin_a_plan_may_only_leave_or_hold():
    o_map, d0 = _near_wall()
    assert 0.0 < d0 < CLEAR_ONLY.min_clearance_m
    obs = observe(o_map)
    assert Gate(CLEAR_ONLY).check(plan((-0.5, 0.0, 0.0)), obs) is None  # away from the wall
    assert Gate(CLEAR_ONLY).check(plan(), obs) is None  # holding: no closer
    assert Gate(CLEAR_ONLY).check(plan((0.1, 0.0, 0.0)), obs) == "unsafe"  # toward it: refused


def test_a_dip_within_dip_m_early_in_the_plan_passes_when_it_recovers_by_recover_s():
    o_map, _ = _near_wall()
    obs = observe(o_map)
    # toward the wall at 4 cm/s, braking to rest at 0.2 s (0.4 cm closer), then back out by 0.5 s
    head = quintic.head_from_state(POS, np.array([0.04, 0.0, 0.0]), np.zeros(3))
    tail = quintic.solve_boundary(head, POS - np.array([0.05, 0.0, 0.0]), np.zeros(3), np.zeros(3), 1.0)
    dip = Trajectory.single(0.0, quintic.from_head_tail(head, tail), 1.0, "dip")
    assert Gate(CLEAR_ONLY).check(dip, obs) is None
    deep = GateConfig(unseen_clearance_m=0.0, view_half_angle_deg=0.0, dip_m=0.0)  # no dip allowed at all
    assert Gate(deep).check(dip, obs) == "unsafe"
    late = GateConfig(unseen_clearance_m=0.0, view_half_angle_deg=0.0, recover_s=0.05)  # it must be back at once
    assert Gate(late).check(dip, obs) == "unsafe"


def test_with_the_clearance_rule_off_a_start_inside_an_obstacle_is_not_judged_by_it():
    known = np.ones(OBS_CFG.shape, bool)
    cfg = GateConfig(min_clearance_m=0.0, unseen_clearance_m=0.3, view_half_angle_deg=0.0)  # unseen rule only
    assert Gate(cfg).check(plan(), observe(blocked_at_start(), known=known)) is None


def test_the_cache_holds_one_step_and_tells_map_layers_apart():
    import dataclasses

    g = Gate(OFF)
    p = plan()
    for k in range(5):
        g.check(p, observe(stamp=float(k)))
    assert len(g._verdicts) == 1  # the old steps' verdicts are gone
    cfg = GateConfig(min_clearance_m=0.0, unseen_clearance_m=0.3, view_half_angle_deg=0.0)
    base = observe(known=np.ones(OBS_CFG.shape, bool))
    i = int((POS[0] + 0.8 - ORIGIN[0]) / OBS_CFG.res_m)
    unseen_ahead = np.ones(OBS_CFG.shape, bool)
    unseen_ahead[i:, :, :] = False
    shared = dataclasses.replace(base, o_known=unseen_ahead)  # the same o_map object, another known layer
    assert shared.o_map is base.o_map
    g = Gate(cfg)
    north = plan((1.0, 0.0, 0.0))
    assert g.check(north, base) is None and g.check(north, shared) == "unseen"
