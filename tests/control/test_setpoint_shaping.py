"""The setpoint stage's feed-forward: the plan sampled ``lead_s`` ahead, the vehicle's drag added to its
acceleration setpoint."""

import numpy as np

from control.setpoints import SetpointConfig, sample
from planner import quintic
from planner.trajectory import Trajectory


def _plan() -> Trajectory:
    head = quintic.head_from_state(np.zeros(3), np.array([0.5, 0.0, 0.0]), np.zeros(3))
    tail = quintic.solve_boundary(head, np.array([2.0, 1.0, 0.0]), np.array([0.8, 0.2, 0.0]), np.zeros(3), 2.0)
    return Trajectory.single(10.0, quintic.from_head_tail(head, tail), 2.0, "test")


def test_no_feed_forward_sends_the_plan_as_it_is():
    plan, ts = _plan(), 10.0 + np.linspace(0.0, 2.0, 9)
    pos, vel, acc = sample(plan, ts, SetpointConfig())
    np.testing.assert_array_equal(pos, plan.sample(ts, 0))
    np.testing.assert_array_equal(vel, plan.sample(ts, 1))
    np.testing.assert_array_equal(acc, plan.sample(ts, 2))


def test_drag_is_fed_forward_and_the_plan_is_led():
    plan, ts = _plan(), 10.0 + np.linspace(0.0, 1.5, 7)
    pos, vel, acc = sample(plan, ts, SetpointConfig(drag_ff_per_s=0.8, lead_s=0.1))
    np.testing.assert_allclose(pos, plan.sample(ts + 0.1, 0))
    np.testing.assert_allclose(vel, plan.sample(ts + 0.1, 1))
    np.testing.assert_allclose(acc, plan.sample(ts + 0.1, 2) + 0.8 * plan.sample(ts + 0.1, 1))
    # Past the plan's end the vehicle is at rest: nothing is fed forward, the end point holds.
    _, v_end, a_end = sample(plan, np.array([13.0]), SetpointConfig(drag_ff_per_s=0.8, lead_s=0.1))
    assert not v_end.any() and not a_end.any()
