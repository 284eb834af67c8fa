"""Properties of the quintic math (Hypothesis): boundary conditions for any start and end state, derivatives that
agree with each other, fits that honour their weights, and a normalisation that undoes itself."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner import quintic
from planner.trajectory import Segment, Trajectory

finite = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
durations = st.floats(0.3, 5.0)


@settings(max_examples=150, deadline=None)
@given(p0=vec3, v0=vec3, a0=vec3, p1=vec3, v1=vec3, a1=vec3, t=durations)
def test_the_boundary_solve_starts_at_the_start_state_and_ends_at_the_end_state(p0, v0, a0, p1, v1, a1, t):
    head = quintic.head_from_state(p0, v0, a0)
    c = quintic.from_head_tail(head, quintic.solve_boundary(head, p1, v1, a1, t))
    for deriv, start, end in ((0, p0, p1), (1, v0, v1), (2, a0, a1)):
        np.testing.assert_allclose(quintic.evaluate(c, 0.0, deriv)[0], start, atol=1e-9)
        np.testing.assert_allclose(quintic.evaluate(c, t, deriv)[0], end, atol=1e-6 * (1 + t ** 3))


@settings(max_examples=100, deadline=None)
@given(c=st.lists(finite, min_size=18, max_size=18).map(lambda x: np.array(x).reshape(3, 6)),
       tau=st.floats(0.0, 3.0))
def test_each_derivative_is_the_slope_of_the_one_below(c, tau):
    h = 1e-5
    for deriv in range(3):
        slope = (quintic.evaluate(c, tau + h, deriv) - quintic.evaluate(c, tau - h, deriv)) / (2 * h)
        np.testing.assert_allclose(quintic.evaluate(c, tau, deriv + 1), slope, rtol=1e-4, atol=1e-3)
    # the basis is the polynomial: a0 + a1 τ + ... + a5 τ⁵
    np.testing.assert_allclose(quintic.evaluate(c, tau)[0], c @ tau ** np.arange(6), rtol=1e-12, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(p0=vec3, v0=vec3, seed=st.integers(0, 10_000))
def test_a_fit_weighs_each_point_and_ignores_the_points_weighted_zero(p0, v0, seed):
    rng = np.random.default_rng(seed)
    head = quintic.head_from_state(p0, v0, np.zeros(3))
    tau = np.linspace(0.2, 2.0, 12)
    points = rng.normal(0.0, 2.0, (12, 3))
    keep = np.arange(12) % 2 == 0
    weighted = quintic.fit_tail(head, tau, points, weights=keep.astype(float))
    subset = quintic.fit_tail(head, tau[keep], points[keep])
    np.testing.assert_allclose(weighted, subset, rtol=1e-5, atol=1e-6)
    # a point weighted heavily is passed closer than with equal weights
    w = np.ones(12)
    w[5] = 1e4
    miss = [np.linalg.norm(quintic.evaluate(quintic.from_head_tail(head, quintic.fit_tail(head, tau, points, ww)),
                                            tau[5])[0] - points[5]) for ww in (np.ones(12), w)]
    assert miss[1] <= miss[0] + 1e-9


@settings(max_examples=60, deadline=None)
@given(tail=st.lists(finite, min_size=9, max_size=9).map(lambda x: np.array(x).reshape(3, 3)),
       horizon=durations, length=st.floats(0.5, 10.0))
def test_normalising_a_tail_undoes_itself_and_scales_each_power_of_the_horizon(tail, horizon, length):
    n = quintic.normalize_tail(tail, horizon, length)
    np.testing.assert_allclose(quintic.denormalize_tail(n, horizon, length), tail, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(n, tail * np.array([horizon ** 3, horizon ** 4, horizon ** 5]) / length, rtol=1e-12,
                               atol=1e-300)


@settings(max_examples=60, deadline=None)
@given(p0=vec3, v0=vec3, p1=vec3, t1=durations, t2=durations, stamp=st.floats(-10.0, 10.0))
def test_a_two_segment_trajectory_runs_each_piece_in_turn_then_holds_its_end(p0, v0, p1, t1, t2, stamp):
    h0 = quintic.head_from_state(p0, v0, np.zeros(3))
    c0 = quintic.from_head_tail(h0, quintic.solve_boundary(h0, p1, np.zeros(3), np.zeros(3), t1))
    h1 = quintic.head_from_state(p1, np.zeros(3), np.zeros(3))
    c1 = quintic.from_head_tail(h1, quintic.solve_boundary(h1, p0, np.zeros(3), np.zeros(3), t2))
    traj = Trajectory(stamp, (Segment(c0, t1), Segment(c1, t2)), "test")
    assert abs(traj.duration_s - (t1 + t2)) < 1e-12 and abs(traj.end_s - (stamp + t1 + t2)) < 1e-12
    mid0, mid1 = stamp + 0.5 * t1, stamp + t1 + 0.5 * t2
    np.testing.assert_allclose(traj.sample(mid0)[0], quintic.evaluate(c0, 0.5 * t1)[0], atol=1e-9)
    np.testing.assert_allclose(traj.sample(mid1)[0], quintic.evaluate(c1, 0.5 * t2)[0], atol=1e-9)
    np.testing.assert_allclose(traj.sample(stamp - 1.0)[0], p0, atol=1e-9)  # before: the start
    np.testing.assert_allclose(traj.sample(traj.end_s + 1.0)[0], p0, atol=1e-6 * (1 + t2 ** 3))  # after: the end
    assert np.all(traj.sample(traj.end_s + 1.0, 1) == 0.0) and np.all(traj.sample(traj.end_s + 1.0, 2) == 0.0)
    pos, vel, acc = traj.state(mid1)
    for deriv, got in enumerate((pos, vel, acc)):
        np.testing.assert_allclose(got, quintic.evaluate(c1, 0.5 * t2, deriv)[0], atol=1e-9)
    assert traj.is_finite()


def _true_fit(seed: int, n: int, t_max: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A known quintic (head and tail) and ``n`` exact samples of it up to ``t_max``."""
    rng = np.random.default_rng(seed)
    head = quintic.head_from_state(rng.normal(0, 1, 3), rng.normal(0, 1, 3), rng.normal(0, 1, 3))
    tail = rng.normal(0, 1, (3, 3))
    tau = np.linspace(t_max / n, t_max, n)
    return head, tail, tau, quintic.evaluate(quintic.from_head_tail(head, tail), tau)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), t_max=st.floats(0.15, 3.0))
def test_exact_samples_give_back_the_tail_they_came_from_at_any_horizon(seed, t_max):
    """The ridge is relative to each column's own scale: it keeps a short horizon (τ⁵ tiny) as exact as a long one."""
    head, _, tau, points = _true_fit(seed, 10, t_max)
    fit = quintic.fit_tail(head, tau, points)
    got = quintic.evaluate(quintic.from_head_tail(head, fit), tau)
    np.testing.assert_allclose(got, points, atol=1e-3 * max(1.0, float(np.abs(points).max())))


def test_one_sample_is_still_a_well_posed_fit_that_passes_it():
    head = quintic.head_from_state(np.zeros(3), np.ones(3), np.zeros(3))
    fit = quintic.fit_tail(head, np.array([1.0]), np.array([[2.0, -1.0, 0.5]]))
    assert np.all(np.isfinite(fit)) and np.abs(fit).max() < 10.0  # the ridge picks the small tail, not a huge one
    got = quintic.evaluate(quintic.from_head_tail(head, fit), 1.0)[0]
    np.testing.assert_allclose(got, [2.0, -1.0, 0.5], atol=1e-3)


def test_the_acceleration_term_holds_the_acceleration_down_where_it_is_asked():
    head, _, tau, points = _true_fit(3, 12, 2.0)
    plain = quintic.fit_tail(head, tau, points)
    at = np.array([1.0, 1.5])
    held = quintic.fit_tail(head, tau, points, acc_weight_s2=50.0, acc_tau=at)
    acc = lambda tail, t: np.abs(quintic.evaluate(quintic.from_head_tail(head, tail), t, 2)).max()  # noqa: E731
    assert acc(held, at) < 0.05 * acc(plain, at)  # held down at acc_tau ...
    assert acc(held, at) < acc(held, np.array([0.2]))  # ... more than elsewhere
    # acc_tau defaults to the fit's own samples
    np.testing.assert_allclose(quintic.fit_tail(head, tau, points, acc_weight_s2=1.0),
                               quintic.fit_tail(head, tau, points, acc_weight_s2=1.0, acc_tau=tau), rtol=1e-12)
    assert not np.allclose(quintic.fit_tail(head, tau, points, acc_weight_s2=1.0, acc_tau=at),
                           quintic.fit_tail(head, tau, points, acc_weight_s2=1.0))
