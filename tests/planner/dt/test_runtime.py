"""The onboard DT runtime (planner/dt/policy.py) on the tiny trained model: what each plan step returns
(``PlanResult``), the gate's check it is handed and its retries (restart, symmetric copies); its results
through the RTG schedule and in a flight's log."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner import quintic
from planner.dt.policy import DTPlanner
from planner.dt.rtg_schedule import ScheduledRTG
from planner.dt.runtime import DTRuntimeConfig
from planner.observation import ObservationConfig, build_observation
from safety.gate import Gate, GateConfig

OBS_CFG = ObservationConfig()
ORIGIN = np.array([-3.9, -3.9, -1.9])
EMPTY = np.zeros(OBS_CFG.shape, np.uint8)
HERE = (1.05, 1.05, -1.5)
NO_RETRIES = DTRuntimeConfig(symmetric_retries=False)
"""The DT's plan as it is: no symmetric retry."""


def _rest_obs(o_map, pos=HERE, vel=(0.0, 0.0, 0.0), goal=(20.0, 1.0, -1.5), yaw=None, stamp=0.0):
    return build_observation(stamp, o_map, ORIGIN, np.asarray(pos, float), np.asarray(vel, float), np.zeros(3),
                             np.asarray(goal, float), OBS_CFG, yaw)


def _wall():
    """A wall across the window whose face lies 0.65 m north (+x) of ``HERE``, the goal beyond it."""
    o_map = EMPTY.copy()
    o_map[56:60, :, :] = 1
    return o_map


def _pillar(x, y, r=0.3):
    o_map = EMPTY.copy()
    cells = np.argwhere(np.ones(OBS_CFG.shape[:2], bool))
    centres = ORIGIN[:2] + (cells + 0.5) * OBS_CFG.res_m
    o_map[tuple(cells[np.hypot(centres[:, 0] - x, centres[:, 1] - y) <= r].T)] = 1
    return o_map


def _end(plan, obs):
    """Where the plan ends, from the observation's position."""
    return plan.sample(np.array([obs.stamp_s + plan.duration_s]))[0] - obs.pos_ned_m


class _Fixed:
    """An ONNX session stand-in that answers every step with one value."""

    def __init__(self, value: float):
        self.value = value

    def run(self, _names, feeds):
        return [np.full(feeds["action"].shape, self.value, np.float32)]


class _Ahead:
    """An ONNX session stand-in that always plans 1 m straight ahead along +x of whatever frame it is asked in."""

    def __init__(self, norm, to=(1.0, 0.0, 0.0)):
        head = quintic.head_from_state(np.zeros(3), np.zeros(3), np.zeros(3))
        tail = quintic.solve_boundary(head, np.asarray(to, float), np.zeros(3), np.zeros(3), 2.0)
        # in network units, unclipped: the tiny model's action range comes from four flights and need not hold a
        # 1 m move (action_in clips to it); the runtime does not clip what the network answers
        self.action = (tail.reshape(-1) / norm.raw_per_net).astype(np.float32)

    def run(self, _names, feeds):
        return [np.broadcast_to(self.action, feeds["action"].shape).astype(np.float32)]


class _Habit(_Ahead):
    """A stand-in that plans straight ahead while it has a history, and along +y from a one-step context."""

    def __init__(self, norm):
        super().__init__(norm)
        self.fresh = _Ahead(norm, (0.0, 1.0, 0.0)).action
        self.calls = []

    def run(self, _names, feeds):
        n = int(feeds["mask"].sum())
        self.calls.append(n)
        return [np.broadcast_to(self.fresh if n == 1 else self.action, feeds["action"].shape).astype(np.float32)]


def _dt(out, cfg=None, gate=None, net=None):
    """A DT planner handed ``gate``'s check (None: no check), its network replaced by ``net(norm)``."""
    p = DTPlanner(out, cfg=cfg, check=None if gate is None else Gate(gate).check)
    if net is not None:
        p._dt = net(p.norm)
    return p


def test_non_finite_output_gives_no_plan(model):
    _, _, out = model
    p = _dt(out)
    obs = _rest_obs(EMPTY, (1.0, 1.0, -1.5))
    assert p.plan(obs).trajectory is not None

    p._dt = _Fixed(np.nan)
    result = p.plan(obs)
    assert result.trajectory is None and result.withheld is None
    assert result.reason == "non_finite" and result.reasons == ("non_finite",)
    assert len(p._ctx) == 1  # the bad step did not enter the context


# Each gate rule, through the check the runtime is handed: (network, observation, a gate that withholds the DT's
# plan for the rule, one that lets the same plan fly).
RULES = {
    "too_fast": (lambda norm: _Fixed(0.99), lambda: _rest_obs(EMPTY, (1.0, 1.0, -1.5)),  # near the tanh limit
                 GateConfig(max_speed_m_s=1.2), GateConfig(max_speed_m_s=1e4)),
    "vertical": (None, lambda: _rest_obs(EMPTY, vel=(0.0, 0.0, 0.3)),  # sinking: the hold dips 0.1 m first
                 GateConfig(max_speed_m_s=100.0, max_vertical_m=0.05),
                 GateConfig(max_speed_m_s=100.0, max_vertical_m=5.0)),
    "unseen": (_Ahead, lambda: _rest_obs(EMPTY, yaw=np.pi),  # facing south, planning north
               GateConfig(), GateConfig(view_half_angle_deg=0.0)),
    "unsafe": (_Ahead, lambda: _rest_obs(_wall()),  # straight on, into the wall
               GateConfig(), GateConfig(min_clearance_m=0.0)),
}


@pytest.mark.parametrize("rule", list(RULES))
def test_a_plan_the_gate_refuses_is_withheld_with_the_gate_s_reason(model, rule):
    _, _, out = model
    net, observe, strict, loose = RULES[rule]
    obs = observe()
    result = _dt(out, NO_RETRIES, strict, net).plan(obs)
    assert result.trajectory is None and result.reason == rule and result.reasons == (rule,)
    assert Gate(strict).check(result.withheld, obs) == rule
    ungated = _dt(out, NO_RETRIES, None, net).plan(obs)  # without a check every plan passes
    passed = _dt(out, NO_RETRIES, loose, net).plan(obs)
    for other in (ungated, passed):  # the withheld plan is the DT's own, the one that flies where the rule allows
        assert other.own and other.reasons == ()
        np.testing.assert_allclose(other.trajectory.segments[0].coeffs, result.withheld.segments[0].coeffs,
                                   atol=1e-12)


def test_level_flight_model_plans_the_horizontal_and_holds_the_goal_altitude(model):
    _, _, out = model
    p = _dt(out, DTRuntimeConfig(symmetric_retries=False))
    assert p.planar  # every expert holds altitude: z is at the normalizers' floor in the card
    level = p.plan(_rest_obs(EMPTY, (1.0, 1.0, -1.5)))
    p.reset(np.zeros(3))
    drifted = p.plan(_rest_obs(EMPTY, (1.0, 1.0, -1.8), vel=(0.0, 0.0, 0.3)))  # 0.3 m low and sinking
    assert level.own and drifted.own
    level, drifted = level.trajectory, drifted.trajectory
    t = np.linspace(0.0, 2.0, 9)
    # the vertical drift does not reach the network (300 sigma if it did): the same horizontal plan, but for the
    # local target's slightly longer horizontal reach from 0.3 m lower
    np.testing.assert_allclose(drifted.sample(t)[:, :2], level.sample(t)[:, :2], atol=2e-3)
    np.testing.assert_allclose(drifted.sample(np.array([2.0]))[0, 2], -1.5, atol=1e-9)  # back at altitude
    np.testing.assert_allclose(drifted.sample(np.array([2.0]), 1)[0, 2], 0.0, atol=1e-9)  # and level


def test_withheld_plan_restarts_the_context_and_asks_again(model):
    _, _, out = model
    results = {}
    for restart in (False, True):
        p = _dt(out, dataclasses.replace(NO_RETRIES, restart_withheld=restart), GateConfig(), _Habit)
        for _ in range(3):  # open space first: three steps of history, each flown as planned
            assert p.plan(_rest_obs(EMPTY)).source == "plan"
        results[restart] = p.plan(_rest_obs(_wall())), p
    withheld, off = results[False]
    assert withheld.trajectory is None and withheld.reason == "unsafe" and len(off._ctx) == 4
    np.testing.assert_allclose(_end(withheld.withheld, _rest_obs(_wall()))[:2], [1.0, 0.0], atol=1e-6)
    result, p = results[True]
    assert result.trajectory is not None and result.source == "restart" and result.reasons == ("unsafe",)
    assert not result.own and result.reason is None
    assert p._dt.calls[-2:] == [4, 1]  # the full history was withheld; from the newest step alone it passes
    np.testing.assert_allclose(_end(result.trajectory, _rest_obs(_wall()))[:2], [0.0, 1.0], atol=1e-6)  # along it
    assert len(p._ctx) == 1  # and the context goes on from there


def test_withheld_plan_is_replaced_by_a_symmetric_copy_that_passes(model):
    _, _, out = model
    obs = _rest_obs(_wall())
    off = _dt(out, NO_RETRIES, GateConfig(), _Ahead).plan(obs)
    assert off.trajectory is None and off.reason == "unsafe"  # straight on, into the wall
    p = _dt(out, dataclasses.replace(NO_RETRIES, symmetric_retries=True), GateConfig(), _Ahead)
    result = p.plan(obs)
    assert result.source == "symmetric" and result.reasons == ("unsafe",)
    assert Gate().check(result.trajectory, obs) is None
    # of the copies that pass (back off, or along the wall either way) the one ending nearest the target
    np.testing.assert_allclose(np.abs(_end(result.trajectory, obs)[:2]), [0.0, 1.0], atol=1e-6)
    assert len(p._ctx) == 1 and p._ctx[-1][1] == p._last_map  # the context keeps the map as flown
    np.testing.assert_array_equal(p._ctx[-1][2], obs.o_target)


def test_scheduled_rtg_switches_mid_flight_and_a_new_flight_starts_over(model):
    _, _, out = model
    dt = DTPlanner(out, rtg=0.0)
    lo, hi = dt.card.rtg_range
    scheduled = ScheduledRTG(dt, [(1.0, hi)])
    obs = _rest_obs(EMPTY)
    seen = []
    for k in range(4):  # plan steps at 2 Hz from t = 5 s: the switch is due 1 s after the first
        assert scheduled.plan(dataclasses.replace(obs, stamp_s=5.0 + 0.5 * k)).trajectory is not None
        seen.append(dt.rtg)
    assert seen == [lo, lo, hi, hi]
    scheduled.reset(obs.goal_ned_m)
    scheduled.plan(dataclasses.replace(obs, stamp_s=20.0))
    assert dt.rtg == lo  # the clock and the RTG restart with the flight


def test_scheduled_rtg_passes_the_dt_s_result_through_whole(model):
    _, _, out = model
    dt = _dt(out, NO_RETRIES, GateConfig(), _Habit)
    twin = _dt(out, NO_RETRIES, GateConfig(), _Habit)  # the same DT, unwrapped
    scheduled = ScheduledRTG(dt, [(0.5, dt.card.rtg_range[1])])
    given = []
    plan = dt.plan
    dt.plan = lambda obs: given.append(plan(obs)) or given[-1]
    # flown, flown, restarted at the wall, then withheld facing away from it: each result as the DT gave it
    steps = ((EMPTY, None), (EMPTY, None), (_wall(), None), (_wall(), np.pi))
    for k, (o_map, yaw) in enumerate(steps):
        obs = _rest_obs(o_map, yaw=yaw, stamp=5.0 + 0.5 * k)
        got = scheduled.plan(obs)
        twin.set_rtg(dt.rtg)
        want = twin.plan(obs)
        assert got is given[-1]
        for f in dataclasses.fields(got):
            a, b = getattr(got, f.name), getattr(want, f.name)
            if f.name == "timings_ms":
                assert a.keys() == b.keys()
            elif f.name in ("trajectory", "withheld"):
                assert (a is None) == (b is None)
                if a is not None:
                    np.testing.assert_allclose(a.segments[0].coeffs, b.segments[0].coeffs, atol=1e-12)
            else:
                assert a == b, f.name
    assert [r.source for r in given[:3]] == ["plan", "plan", "restart"] and dt.rtg == dt.card.rtg_range[1]
    assert given[-1].trajectory is None and given[-1].reasons == ("unseen", "unseen")
    assert given[-1].withheld is not None


def test_a_dt_flight_logs_each_plan_step_with_how_the_plan_came_about(model):
    from sim import scenes
    from sim.dynamics import DynamicsConfig
    from sim.oracle import OracleSensing
    from sim.rollout import EpisodeConfig, fly
    from sim.world import box

    _, _, out = model
    # A wall across the way 2.5 m ahead. At rest facing +x the stand-in's first plan (+y, from a one-step context)
    # is outside the camera's view and a symmetric copy flies; at the wall the straight plan is withheld and the
    # restart (+y again) goes round it.
    world = scenes.scene([box((12.5, 9.5), (0.1, 1.0), 0.0, 5.0)], (10.0, 10.0, -1.5), (16.0, 10.0, -1.5))
    gate = GateConfig(max_speed_m_s=100.0)  # the stand-in's fixed tail from a moving start is fast
    p = _dt(out, DTRuntimeConfig(), gate, _Habit)
    results = []
    plan = p.plan
    p.plan = lambda obs: results.append(plan(obs)) or results[-1]
    log = fly(world, p, OracleSensing(world, OBS_CFG), OBS_CFG, EpisodeConfig(time_limit_s=3.0, gate=gate),
              DynamicsConfig())
    steps = [e for e in log.events if e["kind"] == "plan"]
    assert len(steps) == len(results) == len(log.plan_ms) == 6  # 3 s at 2 Hz
    for e, r in zip(steps, results):
        flown = r.trajectory is not None
        assert e["source"] == (r.source if flown else None)
        assert e["own"] == r.own and e["guided"] == r.guided and "widened" not in e
        assert e["reasons"] == list(r.reasons)
    no_plan = [e for e in log.events if e["kind"] == "no_plan"]
    assert len(no_plan) == sum(r.trajectory is None for r in results)
    assert not any(e["gate"] for e in no_plan)  # the DT asked the same gate: nothing it returned was refused
    counts = {s: sum(e["source"] == s for e in steps) for s in ("plan", "restart", "symmetric")}
    assert counts["symmetric"] >= 1 and counts["restart"] >= 1
    assert steps[0]["source"] == "symmetric" and steps[0]["reasons"] == ["unseen"]
    assert next(e["reasons"] for e in steps if e["source"] == "restart") == ["unsafe"]



class _CountingEncoder:
    """An encoder stand-in that counts the maps it encodes and answers zeros."""

    def __init__(self, dim: int):
        self.dim, self.calls = dim, 0

    def run(self, _names, feeds):
        self.calls += 1
        return [np.zeros((1, self.dim), np.float32)]


def test_a_map_seen_before_reuses_its_latent_until_it_is_forgotten(model):
    _, _, out = model
    p = _dt(out)
    dim = p.encode(EMPTY).shape[-1]
    p._enc = enc = _CountingEncoder(dim)
    wall = _wall()
    p.encode(EMPTY), p.encode(wall), p.encode(EMPTY)
    assert enc.calls == 1  # EMPTY's latent came from before the stand-in; the wall's was new
    p._latent(3, np.packbits(wall.astype(bool)).tobytes(), wall)  # a copy's latent (symmetry 3)
    assert enc.calls == 2
    p.forget_latents(syms=range(1, 8))  # the copies' latents only
    p.encode(wall)
    assert enc.calls == 2
    p._latent(3, np.packbits(wall.astype(bool)).tobytes(), wall)
    assert enc.calls == 3
    p.forget_latents(wall)  # one map, every symmetry
    p.encode(EMPTY)
    assert enc.calls == 3
    p.encode(wall)
    assert enc.calls == 4
    p.forget_latents()
    p.encode(EMPTY)
    assert enc.calls == 5
