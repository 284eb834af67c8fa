import numpy as np

from sim.dynamics import DynamicsConfig, Multicopter


def _run(dyn, pos_sp, vel=None, acc=None, seconds=10.0, yaw_sp=None):
    vel = np.zeros(3) if vel is None else vel
    acc = np.zeros(3) if acc is None else acc
    for _ in range(int(seconds / dyn.dt)):
        dyn.step(np.asarray(pos_sp, float), vel, acc, yaw_sp)


def test_reaches_a_position_setpoint_and_settles():
    dyn = Multicopter(DynamicsConfig(), np.array([0.0, 0.0, -1.5]))
    _run(dyn, [3.0, -2.0, -2.0], seconds=15.0)
    np.testing.assert_allclose(dyn.pos, [3.0, -2.0, -2.0], atol=0.02)
    assert np.linalg.norm(dyn.vel) < 0.02


def test_velocity_and_acceleration_limits_hold():
    # As in PX4 the limits apply to the setpoints; the lagged vehicle may overshoot the speed a little.
    cfg = DynamicsConfig(vel_max_xy_m_s=1.0, acc_max_xy_m_s2=2.0)
    dyn = Multicopter(cfg, np.zeros(3) - [0, 0, 2])
    peak_v = peak_a = 0.0
    for _ in range(800):
        dyn.step(np.array([50.0, 0.0, -2.0]), np.zeros(3), np.zeros(3))
        peak_v = max(peak_v, np.hypot(*dyn.vel[:2]))
        peak_a = max(peak_a, np.hypot(*dyn.acc[:2]))
    assert 0.95 < peak_v <= 1.1
    assert peak_a <= 2.0 + 1e-6 + cfg.drag_per_s * peak_v


def test_tracks_a_moving_reference_with_feedforward():
    dyn = Multicopter(DynamicsConfig(), np.array([0.0, 0.0, -1.5]))
    v = np.array([0.8, 0.0, 0.0])
    errs = []
    for k in range(1000):
        t = k * dyn.dt
        dyn.step(np.array([0.8 * t, 0.0, -1.5]), v, np.zeros(3))
        errs.append(abs(dyn.pos[0] - 0.8 * (t + dyn.dt)))
    assert max(errs[-300:]) < 0.05  # feed-forward + integrator: the lag vanishes


def test_deterministic_for_a_seed_with_gusts():
    cfg = DynamicsConfig(gust_std_m_s2=0.5)
    a, b, c = (Multicopter(cfg, np.array([0.0, 0.0, -1.5]), seed=s) for s in (3, 3, 4))
    for d in (a, b, c):
        _run(d, [1.0, 0.0, -1.5], seconds=3.0)
    np.testing.assert_array_equal(a.pos, b.pos)
    assert not np.allclose(a.pos, c.pos)


def test_yaw_turns_at_limited_rate_the_short_way():
    cfg = DynamicsConfig()
    dyn = Multicopter(cfg, np.array([0.0, 0.0, -1.5]), yaw_rad=3.0)
    _run(dyn, [0.0, 0.0, -1.5], seconds=0.5, yaw_sp=-3.0)  # shortest turn is +0.28 rad through pi
    assert abs(abs(dyn.yaw) - np.pi) < 0.2
    dyn2 = Multicopter(cfg, np.zeros(3), yaw_rad=0.0)
    _run(dyn2, [0.0, 0.0, 0.0], seconds=1.0, yaw_sp=3.0)
    assert abs(dyn2.yaw - cfg.yaw_rate_max_rad_s * 1.0) < 0.02


def _open_loop(**kw):
    """No feedback, no drag, no lag: the vehicle's acceleration is the acceleration feed-forward, as shaped by
    the jerk limit and the delay alone."""
    gains = dict(pos_p_xy=0.0, pos_p_z=0.0, vel_p_xy=0.0, vel_i_xy=0.0, vel_d_xy=0.0, vel_p_z=0.0, vel_i_z=0.0,
                 drag_per_s=0.0, tau_s=0.0)
    return Multicopter(DynamicsConfig(**{**gains, **kw}), np.zeros(3))


def _acc_trace(dyn, acc_ff, steps):
    out = []
    for _ in range(steps):
        dyn.step(dyn.pos.copy(), np.zeros(3), np.asarray(acc_ff, float))
        out.append(dyn.acc[0])
    return np.array(out)


def test_a_step_in_the_command_appears_after_the_delay():
    trace = _acc_trace(_open_loop(jerk_max_m_s3=0.0, delay_s=0.1), [1.0, 0.0, 0.0], 30)
    assert np.all(trace[:10] == 0.0)  # 0.1 s at 100 Hz
    np.testing.assert_allclose(trace[10:], 1.0)
    undelayed = _acc_trace(_open_loop(jerk_max_m_s3=0.0), [1.0, 0.0, 0.0], 3)
    np.testing.assert_allclose(undelayed, 1.0)


def test_the_delay_shifts_the_closed_loop_response():
    cfg = DynamicsConfig(delay_s=0.12)
    late, now = Multicopter(cfg, np.zeros(3)), Multicopter(DynamicsConfig(), np.zeros(3))
    first = {}
    for name, dyn in (("late", late), ("now", now)):
        for k in range(100):
            dyn.step(np.array([0.5, 0.0, 0.0]), np.zeros(3), np.zeros(3))
            if dyn.acc[0] != 0.0:
                first[name] = k
                break
    assert first == {"now": 0, "late": 12}


def test_jerk_limit_zero_means_none():
    np.testing.assert_allclose(_acc_trace(_open_loop(jerk_max_m_s3=0.0), [2.0, 0.0, 0.0], 2), 2.0)
    limited = _acc_trace(_open_loop(), [2.0, 0.0, 0.0], 3)  # today's 20 m/s^3: 0.2 m/s^2 per 10 ms step
    np.testing.assert_allclose(limited, [0.2, 0.4, 0.6])


def test_tilt_limit_bounds_the_horizontal_demand():
    cfg = DynamicsConfig(tilt_max_deg=10.0, acc_max_xy_m_s2=20.0, drag_per_s=0.0, jerk_max_m_s3=0.0)
    dyn = Multicopter(cfg, np.array([0.0, 0.0, -1.5]))
    peak = 0.0
    for _ in range(300):
        dyn.step(np.array([50.0, 30.0, -1.5]), np.zeros(3), np.zeros(3))
        peak = max(peak, float(np.hypot(*dyn.acc[:2])))
    limit = 9.81 * np.tan(np.radians(10.0))
    assert limit - 0.05 < peak <= limit + 1e-9
    assert DynamicsConfig().tilt_max_deg == 0.0  # off by default: today's acc_max_xy alone binds


def test_the_estimate_wanders_from_the_truth_and_the_controller_follows_the_estimate():
    """With wander, holding a setpoint keeps the *estimate* there while the truth strays by about the wander's
    std; without it the estimate is the truth."""
    import dataclasses

    calm = DynamicsConfig(rate_hz=100.0)
    still = Multicopter(calm, np.zeros(3))
    assert still.estimate().pos_ned_m.tolist() == still.state().pos_ned_m.tolist()
    cfg = dataclasses.replace(calm, est_pos_std_m=0.1, est_vel_std_m_s=0.0, est_tau_s=2.0)
    dyn = Multicopter(cfg, np.zeros(3), seed=3)
    est_err, true_err = [], []
    for k in range(6000):
        dyn.step(np.zeros(3), np.zeros(3), np.zeros(3))
        if k >= 1000:
            est_err.append(np.linalg.norm(dyn.estimate().pos_ned_m[:2]))
            true_err.append(dyn.state().pos_ned_m[:2])
    true_err = np.asarray(true_err)
    true_rms = float(np.sqrt(np.mean(np.sum(true_err**2, axis=1))))
    assert np.sqrt(np.mean(np.square(est_err))) < 0.6 * true_rms  # the controller holds the estimate...
    assert 0.05 < float(np.std(true_err[:, 0])) < 0.2  # ...while the truth wanders ~0.1 m
    again = Multicopter(cfg, np.zeros(3), seed=3)
    again.step(np.zeros(3), np.zeros(3), np.zeros(3))
    other = Multicopter(cfg, np.zeros(3), seed=4)
    other.step(np.zeros(3), np.zeros(3), np.zeros(3))
    first = Multicopter(cfg, np.zeros(3), seed=3)
    first.step(np.zeros(3), np.zeros(3), np.zeros(3))
    assert first.estimate().pos_ned_m.tolist() == again.estimate().pos_ned_m.tolist()  # seeded
    assert first.estimate().pos_ned_m.tolist() != other.estimate().pos_ned_m.tolist()
