"""The stop checks count where the vehicle, not its reference, comes to rest (``overshoot_s``, D46)."""

from __future__ import annotations

import numpy as np
import pytest

from planner import quintic
from planner.fallback import FallbackConfig, brake, fallback, then_stop
from planner.trajectory import Trajectory
from sim.dynamics import DynamicsConfig, Multicopter

START = np.array([0.0, 0.0, -1.5])


def straight(speed: float) -> Trajectory:
    head = quintic.head_from_state(START, np.array([speed, 0.0, 0.0]), np.zeros(3))
    tail = quintic.solve_boundary(head, START + np.array([2.0 * speed, 0.0, 0.0]), np.array([speed, 0.0, 0.0]),
                                  np.zeros(3), 2.0)
    return Trajectory.single(0.0, quintic.from_head_tail(head, tail), 2.0, "test")


@pytest.mark.parametrize("speed", [0.6, 1.0, 1.2])
def test_the_simulated_vehicle_runs_on_past_a_stop_by_about_the_default_overshoot(speed):
    dyn = Multicopter(DynamicsConfig(), START)
    for _ in range(3000):  # 30 s at the speed: the controller settled
        dyn.step(START + np.array([speed * dyn.t, 0.0, 0.0]), np.array([speed, 0.0, 0.0]), np.zeros(3))
    t0 = dyn.t
    stop = brake(t0, START + np.array([speed * t0, 0.0, 0.0]), np.array([speed, 0.0, 0.0]), np.zeros(3),
                 FallbackConfig())
    end_x = stop.sample(np.array([stop.end_s]))[0][0]
    furthest = -np.inf
    for _ in range(int((stop.duration_s + 2.0) / dyn.dt)):
        t = np.array([dyn.t])
        dyn.step(stop.sample(t)[0], stop.sample(t, 1)[0], stop.sample(t, 2)[0])
        furthest = max(furthest, dyn.pos[0])
    assert furthest - end_x == pytest.approx(0.085 * speed, abs=0.015)


def test_then_stop_adds_the_point_the_vehicle_runs_on_to():
    plan = straight(0.8)
    _, pts0 = then_stop(plan, 0.0, 1.5, FallbackConfig(), 16, 8)
    dt1, pts1 = then_stop(plan, 0.0, 1.5, FallbackConfig(overshoot_s=0.085), 16, 8)
    np.testing.assert_allclose(pts1[:-1], pts0, atol=1e-12)
    np.testing.assert_allclose(pts1[-1], pts0[-1] + 0.085 * plan.state(1.5)[1], atol=1e-12)
    assert len(dt1) == len(pts1) and np.all(np.diff(dt1) > 0)


def test_a_plan_whose_stop_the_vehicle_would_overrun_into_an_obstacle_is_not_kept():
    plan = straight(1.0)  # at 1 m/s; asked at 0.5 s it brakes from 1.0 s, stopping 0.67 m on, at x = 1.67
    face = 1.67 + 0.3 + 0.04  # the reference's stop keeps 0.34 m; the vehicle, 0.085 m further on, 0.255 m
    ahead = lambda pts: face - pts[:, 0]  # noqa: E731
    assert fallback(plan, 0.5, FallbackConfig(), ahead) is plan
    assert fallback(plan, 0.5, FallbackConfig(overshoot_s=0.085), ahead).planner == "brake"
