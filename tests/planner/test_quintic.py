import numpy as np

from planner import quintic
from planner.trajectory import Trajectory


def _coeffs(seed=0):
    return np.random.default_rng(seed).normal(size=(3, 6))


def test_derivatives_match_finite_differences():
    c = _coeffs()
    t = np.linspace(0.1, 1.9, 7)
    h = 1e-5
    for d in range(3):
        num = (quintic.evaluate(c, t + h, d) - quintic.evaluate(c, t - h, d)) / (2 * h)
        np.testing.assert_allclose(quintic.evaluate(c, t, d + 1), num, rtol=1e-6, atol=1e-6)


def test_head_reproduces_the_reference_state():
    pos, vel, acc = np.array([1.0, 2.0, -1.5]), np.array([0.5, -0.2, 0.0]), np.array([0.1, 0.3, -0.2])
    c = quintic.from_head_tail(quintic.head_from_state(pos, vel, acc), _coeffs()[:, 3:])
    np.testing.assert_allclose(quintic.evaluate(c, 0.0, 0)[0], pos)
    np.testing.assert_allclose(quintic.evaluate(c, 0.0, 1)[0], vel)
    np.testing.assert_allclose(quintic.evaluate(c, 0.0, 2)[0], acc)


def test_fit_tail_recovers_a_quintic_exactly():
    c = _coeffs(1)
    t = np.linspace(0.05, 2.0, 40)
    tail = quintic.fit_tail(c[:, :3], t, quintic.evaluate(c, t), ridge=0.0)
    np.testing.assert_allclose(tail, c[:, 3:], rtol=1e-7, atol=1e-9)


def test_boundary_solution_hits_the_end_state():
    head = quintic.head_from_state(np.zeros(3), np.array([0.8, 0, 0]), np.zeros(3))
    end = (np.array([2.0, 0.5, 0.0]), np.array([0.8, 0.1, 0.0]), np.zeros(3))
    c = quintic.from_head_tail(head, quintic.solve_boundary(head, *end, 2.0))
    for d in range(3):
        np.testing.assert_allclose(quintic.evaluate(c, 2.0, d)[0], end[d], atol=1e-9)


def test_normalization_roundtrips_and_is_order_one_for_a_typical_action():
    head = quintic.head_from_state(np.zeros(3), np.array([0.8, 0, 0]), np.zeros(3))
    tail = quintic.solve_boundary(head, np.array([1.6, 0.8, 0]), np.array([0.8, 0, 0]), np.zeros(3), 2.0)
    n = quintic.normalize_tail(tail, 2.0, 1.6)
    np.testing.assert_allclose(quintic.denormalize_tail(n, 2.0, 1.6), tail)
    assert 0.1 < np.abs(n).max() < 10.0
    assert np.abs(tail).min() < 0.1 * np.abs(n).max()  # raw a5 is much smaller than its normalized value


def test_trajectory_samples_segments_in_order_and_holds_at_the_end():
    c1 = quintic.from_head_tail(quintic.head_from_state(np.zeros(3), np.array([1.0, 0, 0]), np.zeros(3)),
                                np.zeros((3, 3)))
    c2 = quintic.from_head_tail(quintic.head_from_state(np.array([1.0, 0, 0]), np.zeros(3), np.zeros(3)),
                                np.zeros((3, 3)))
    from planner.trajectory import Segment

    traj = Trajectory(10.0, (Segment(c1, 1.0), Segment(c2, 1.0)))
    np.testing.assert_allclose(traj.sample([10.5, 11.5, 20.0]), [[0.5, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    np.testing.assert_allclose(traj.sample([10.5, 20.0], 1), [[1.0, 0, 0], [0, 0, 0]])
    assert traj.duration_s == 2.0 and traj.end_s == 12.0
    assert traj.is_finite()
    bad = Trajectory.single(0.0, np.full((3, 6), np.nan), 1.0)
    assert not bad.is_finite()


def test_fit_tail_with_an_acceleration_weight_trades_a_little_miss_for_a_gentler_plan():
    head = quintic.head_from_state(np.zeros(3), np.array([0.8, 0.0, 0.0]), np.zeros(3))
    tau = np.linspace(0.2, 2.0, 10)
    pts = np.stack([0.8 * tau, np.zeros_like(tau), np.zeros_like(tau)], axis=1)
    pts[7:, 1] += 0.3  # the last samples pushed sideways
    fine = np.linspace(0.0, 2.0, 81)

    def peak_acc(tail):
        return np.linalg.norm(quintic.evaluate(quintic.from_head_tail(head, tail), fine, 2), axis=1).max()

    def miss(tail):
        return np.linalg.norm(quintic.evaluate(quintic.from_head_tail(head, tail), tau) - pts, axis=1).max()

    plain = quintic.fit_tail(head, tau, pts)
    np.testing.assert_allclose(quintic.fit_tail(head, tau, pts, acc_weight_s2=0.0), plain)
    gentle = quintic.fit_tail(head, tau, pts, acc_weight_s2=0.1, acc_tau=fine)
    assert peak_acc(plain) > 3.0 and peak_acc(gentle) < 0.2 * peak_acc(plain)
    assert miss(plain) < miss(gentle) < 0.3  # it still bends toward the pushed samples
    # the head's own acceleration counts too: a start at 2 m/s^2 is eased off, not kept
    hot = quintic.head_from_state(np.zeros(3), np.array([0.8, 0.0, 0.0]), np.array([0.0, 2.0, 0.0]))
    for weight, bound in ((0.0, None), (0.3, 1.0)):
        tail = quintic.fit_tail(hot, tau, pts, acc_weight_s2=weight, acc_tau=fine)
        acc_end = np.linalg.norm(quintic.evaluate(quintic.from_head_tail(hot, tail), 2.0, 2)[0])
        assert acc_end > 5.0 if bound is None else acc_end < bound
