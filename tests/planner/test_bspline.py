"""Uniform cubic B-spline math: start state, derivatives, exact conversion to segments, the shared cost terms."""

from __future__ import annotations

import numpy as np
import pytest

from planner.experts import bspline

TS = 0.6


def _ctrl(n: int = 9, seed: int = 0, spread: float = 0.5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0.3, spread, size=(n, 2)), axis=0)


def test_start_points_give_the_start_state():
    pos, vel, acc = np.array([1.0, -2.0, 3.0]), np.array([0.7, 0.1, -0.2]), np.array([0.3, -0.5, 0.05])
    head = bspline.start_points(pos, vel, acc, TS)
    ctrl = np.vstack([head, np.ones((4, 3))])
    p, v, a = bspline.start_state(ctrl, TS)
    np.testing.assert_allclose(p, pos, atol=1e-12)
    np.testing.assert_allclose(v, vel, atol=1e-12)
    np.testing.assert_allclose(a, acc, atol=1e-12)
    for deriv, want in ((0, pos), (1, vel), (2, acc)):
        np.testing.assert_allclose(bspline.evaluate(ctrl, TS, 0.0, deriv)[0], want, atol=1e-12)


@pytest.mark.parametrize("deriv", [1, 2, 3])
def test_derivatives_match_finite_differences(deriv):
    ctrl = _ctrl()
    t = np.linspace(0.05, bspline.duration(len(ctrl), TS) - 0.05, 37)
    t = t[np.abs(t / TS - np.round(t / TS)) > 0.01]  # jerk jumps at the knots
    h = 1e-5
    fd = (bspline.evaluate(ctrl, TS, t + h, deriv - 1) - bspline.evaluate(ctrl, TS, t - h, deriv - 1)) / (2 * h)
    np.testing.assert_allclose(bspline.evaluate(ctrl, TS, t, deriv), fd, atol=1e-5)


def test_position_is_continuous_to_the_second_derivative_across_knots():
    ctrl = _ctrl()
    knots = TS * np.arange(1, len(ctrl) - 3)
    for deriv in (0, 1, 2):
        left = bspline.evaluate(ctrl, TS, knots - 1e-9, deriv)
        right = bspline.evaluate(ctrl, TS, knots + 1e-9, deriv)
        np.testing.assert_allclose(left, right, atol=1e-6)


def test_trajectory_conversion_is_exact():
    ctrl = np.column_stack([_ctrl(10), np.linspace(-1.5, -1.0, 10)])
    traj = bspline.to_trajectory(ctrl, TS, 7.0, "test")
    assert traj.stamp_s == 7.0 and traj.planner == "test"
    assert len(traj.segments) == len(ctrl) - 3
    assert traj.duration_s == pytest.approx(bspline.duration(len(ctrl), TS))
    t = np.linspace(0.0, traj.duration_s - 1e-9, 101)
    for deriv in (0, 1, 2, 3):
        np.testing.assert_allclose(traj.sample(7.0 + t, deriv), bspline.evaluate(ctrl, TS, t, deriv), atol=1e-9)
    for seg in traj.segments:
        assert np.all(seg.coeffs[:, 4:] == 0.0)


def test_trajectory_can_be_cut_short():
    ctrl = np.column_stack([_ctrl(10), np.zeros(10)])
    traj = bspline.to_trajectory(ctrl, TS, 0.0, "test", duration_s=1.5)
    assert traj.duration_s == pytest.approx(1.5)
    assert [s.duration_s for s in traj.segments] == pytest.approx([TS, TS, 0.3])
    np.testing.assert_allclose(traj.sample(1.4), bspline.evaluate(ctrl, TS, 1.4), atol=1e-12)


def test_smooth_feasible_cost_value_and_gradient():
    ctrl = _ctrl(12, seed=3, spread=0.8)  # steps large enough that speed and acceleration limits are exceeded
    cost = bspline.SmoothFeasibleCost(len(ctrl), TS, 1.0, 0.1, 0.8, 2.0)
    f, g = cost(ctrl)
    jerk = ctrl[3:] - 3 * ctrl[2:-1] + 3 * ctrl[1:-2] - ctrl[:-3]
    vel = np.diff(ctrl, axis=0) / TS
    acc = np.diff(vel, axis=0) / TS
    ev = np.sign(vel) * np.maximum(np.abs(vel) - 0.8, 0.0)
    ea = np.sign(acc) * np.maximum(np.abs(acc) - 2.0, 0.0)
    assert (ev != 0).any() and (ea != 0).any()
    assert f == pytest.approx(np.sum(jerk**2) + 0.1 * (np.sum(ev**2) / TS**2 + np.sum(ea**2)))
    fd = np.zeros_like(ctrl)
    for idx in np.ndindex(ctrl.shape):
        d = np.zeros_like(ctrl)
        d[idx] = 1e-6
        fd[idx] = (cost(ctrl + d)[0] - cost(ctrl - d)[0]) / 2e-6
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-5)


def test_hessian_of_the_jerk_term_is_exact():
    ctrl = np.column_stack([np.arange(8) * 0.1, np.zeros(8)])  # slow: no feasibility row is active
    cost = bspline.SmoothFeasibleCost(len(ctrl), TS, 1.0, 0.1, 0.8, 2.0)
    h = cost.hessian(ctrl, 3, 8)
    d = np.diff(np.eye(8), 3, axis=0)[:, 3:]
    np.testing.assert_allclose(h, np.kron(2.0 * d.T @ d, np.eye(2)))


def test_barrier_pieces_and_derivatives():
    s = 0.5
    c = np.array([-0.3, 0.0, 0.2, 0.5, 0.9])
    f, df = bspline.barrier(c, s)
    want = [0.0, 0.0, 0.2**3, 0.5**3, 3 * s * 0.9**2 - 3 * s**2 * 0.9 + s**3]
    np.testing.assert_allclose(f, want, atol=1e-12)
    h = 1e-6
    np.testing.assert_allclose(df, (bspline.barrier(c + h, s)[0] - bspline.barrier(c - h, s)[0]) / (2 * h),
                               atol=1e-6)
    np.testing.assert_allclose(bspline.barrier_curvature(c, s),
                               (bspline.barrier(c + h, s)[1] - bspline.barrier(c - h, s)[1]) / (2 * h), atol=1e-5)


@pytest.mark.parametrize("precondition", [False, True])
def test_optimize_moves_only_the_free_points(precondition):
    ctrl = _ctrl(8)
    target = np.linspace([0.0, 0.0], [3.0, 1.0], 8)

    def cost(q):
        return float(np.sum((q - target) ** 2)), 2.0 * (q - target)

    hess = 2.0 * np.eye(8) if precondition else None
    out = bspline.optimize(ctrl, 3, 7, cost, 200, hess)
    np.testing.assert_allclose(out[:3], ctrl[:3])
    np.testing.assert_allclose(out[7:], ctrl[7:])
    np.testing.assert_allclose(out[3:7], target[3:7], atol=1e-4)
