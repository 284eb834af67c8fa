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
