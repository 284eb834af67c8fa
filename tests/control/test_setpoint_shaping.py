"""The setpoint stage's feed-forward: the plan sampled ``lead_s`` ahead, the vehicle's drag added to its
acceleration setpoint."""

import numpy as np
import pytest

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


def test_the_heading_looks_along_the_flown_plan_else_toward_where_a_withheld_plan_ends():
    from control.setpoints import heading

    here = np.array([1.0, 1.0, -1.5])
    still = Trajectory.hold(0.0, here)
    east = Trajectory.hold(0.0, here + np.array([0.0, 3.0, 0.0]))  # a plan that ends 3 m east
    north = Trajectory.hold(0.0, here + np.array([2.0, 0.0, 0.0]))
    assert heading(north, here, 0.0, 1.0) == pytest.approx(0.0)  # toward the flown plan
    assert heading(north, here, 0.0, 1.0, withheld=east) == pytest.approx(0.0)  # it wins over a withheld one
    assert heading(still, here, 0.0, 1.0) is None  # nothing ahead: hold the heading
    assert heading(still, here, 0.0, 1.0, withheld=east) == pytest.approx(np.pi / 2)  # look where it would go
    assert heading(still, here, 0.0, 1.0, withheld=Trajectory.hold(0.0, here + np.array([0.1, 0.1, 0.0]))) is None
    south_west = Trajectory.hold(0.0, here - np.array([1.0, 1.0, 0.0]))
    assert heading(south_west, here, 0.0, 1.0) == pytest.approx(-3 * np.pi / 4)  # from here, not from the origin
