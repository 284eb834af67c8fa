"""Multicopter translational dynamics behind a PX4-like cascaded position controller.

PX4's multicopter position controller (``PositionControl``) turns a position + velocity + acceleration setpoint
into an acceleration demand: ``vel_sp = vel_ff + Kp_pos (pos_sp - pos)`` (limited), then
``acc_sp = acc_ff + Kp_vel e_v + Ki_vel int(e_v) - Kd_vel a`` (limited by the acceleration and tilt limits).
Attitude and thrust are not simulated; the vehicle reaches the demanded acceleration through an optional jerk limit,
an optional pure delay and a first-order lag, which is what the planner sees of them. Integrated at a fixed rate,
deterministic for a seed (the optional gust noise is seeded). Named vehicles: :mod:`sim.presets`.
The controller acts on an estimated state that can wander from the truth (``estimate()``), as PX4 acts on EKF2's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

G_M_S2 = 9.81

@dataclass(frozen=True)
class DynamicsConfig:
    """The simulated vehicle. Each field names its PX4 counterpart; the defaults are the project's ``ideal``
    vehicle (``config/dynamics/ideal.yaml``), ``config/dynamics/px4_sih.yaml`` is calibrated to PX4 SIH."""

    rate_hz: float = field(default=100.0, metadata={"min": 100.0, "max": 2000.0})
    """Integration rate (PX4 runs the position controller at the estimator's rate, ~100 Hz in SIH)."""
    pos_p_xy: float = field(default=0.95, metadata={"min": 0.0})
    """MPC_XY_P: horizontal position error to velocity setpoint (PX4 default 0.95)."""
    pos_p_z: float = field(default=1.0, metadata={"min": 0.0})
    """MPC_Z_P (PX4 default 1.0)."""
    vel_p_xy: float = field(default=1.8, metadata={"min": 0.0})
    """MPC_XY_VEL_P_ACC: horizontal velocity error to acceleration (PX4 default 1.8)."""
    vel_i_xy: float = field(default=0.4, metadata={"min": 0.0})
    """MPC_XY_VEL_I_ACC (PX4 default 0.4)."""
    vel_d_xy: float = field(default=0.2, metadata={"min": 0.0})
    """MPC_XY_VEL_D_ACC, on the vehicle's acceleration (PX4 default 0.2)."""
    vel_p_z: float = field(default=4.0, metadata={"min": 0.0})
    """MPC_Z_VEL_P_ACC (PX4 default 4.0)."""
    vel_i_z: float = field(default=2.0, metadata={"min": 0.0})
    """MPC_Z_VEL_I_ACC (PX4 default 2.0)."""
    vel_d_z: float = field(default=0.0, metadata={"min": 0.0})
    """MPC_Z_VEL_D_ACC (PX4 default 0.0)."""
    vel_max_xy_m_s: float = field(default=2.0, metadata={"min": 0.1})
    """MPC_XY_VEL_MAX: limit of the horizontal velocity setpoint (PX4 default 12 m/s)."""
    vel_max_z_m_s: float = field(default=1.0, metadata={"min": 0.1})
    """MPC_Z_VEL_MAX_UP / MPC_Z_VEL_MAX_DN, one symmetric limit here."""
    acc_max_xy_m_s2: float = field(default=3.0, metadata={"min": 0.1})
    """Limit of the horizontal acceleration demand. PX4's MPC_ACC_HOR (3 m/s^2) bounds only its own auto-mode
    trajectory generator; in offboard PX4's controller is bounded by the tilt limit alone (``tilt_max_deg``)."""
    acc_max_z_m_s2: float = field(default=3.0, metadata={"min": 0.1})
    """Limit of the vertical acceleration demand (PX4: the thrust limits MPC_THR_MIN / MPC_THR_MAX)."""
    tilt_max_deg: float = field(default=0.0, metadata={"min": 0.0, "max": 89.0})
    """MPC_TILTMAX_AIR: the horizontal acceleration demand is also limited to g tan(tilt); 0 = no tilt limit."""
    jerk_max_m_s3: float = field(default=20.0, metadata={"min": 0.0})
    """Jerk limit on the acceleration demand; 0 = none. PX4's MPC_JERK_AUTO shapes only its auto-mode
    trajectories and is not applied to offboard setpoints."""
    delay_s: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    """Pure delay of the thrust response to the acceleration demand (PX4: estimator, attitude loop and motor
    latency, 0.08-0.12 s in SIH logs); 0 = none. Rounded to whole integration steps."""
    tau_s: float = field(default=0.08, metadata={"min": 0.0, "max": 1.0})
    """Time constant of the attitude/thrust response (acceleration lag; PX4 SIH logs: 0.14-0.22 s)."""
    drag_per_s: float = field(default=0.1, metadata={"min": 0.0})
    """Linear drag the controller has to fight (its integrator removes the steady error). SIH: SIH_KDV / SIH_MASS
    (1.0 /s); PX4's controller has no drag feed-forward."""
    gust_std_m_s2: float = field(default=0.0, metadata={"min": 0.0})
    """Std of a random acceleration disturbance (a seeded first-order process); 0 = calm."""
    gust_tau_s: float = field(default=1.0, metadata={"min": 0.01})
    est_pos_std_m: float = field(default=0.0, metadata={"min": 0.0, "max": 2.0})
    """Std of the position estimate's wander from the truth, per axis (EKF2's output error; its inputs
    EKF2_GPS_P_NOISE, EKF2_ACC_NOISE, EKF2_GYR_NOISE): a seeded first-order process. The controller, the
    planners and the onboard code see the estimate; collisions and metrics are judged on the truth. 0 = exact."""
    est_vel_std_m_s: float = field(default=0.0, metadata={"min": 0.0, "max": 2.0})
    """Std of the velocity estimate's wander, per axis (EKF2_GPS_V_NOISE's effect); 0 = exact."""
    est_tau_s: float = field(default=2.0, metadata={"min": 0.05})
    """Correlation time of the estimate's wander (EKF2's GPS fusion pulls it back over seconds)."""
    yaw_p: float = field(default=2.8, metadata={"min": 0.0})
    """MC_YAW_P: yaw error to yaw rate."""
    yaw_rate_max_rad_s: float = field(default=0.785, metadata={"min": 0.01})
    """MPC_YAWRAUTO_MAX (45 deg/s)."""


@dataclass(frozen=True)
class VehicleState:
    """The simulated vehicle's state (local NED)."""

    stamp_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    yaw_rad: float = 0.0
    """Heading, from north toward east. Roll and pitch are not simulated (the vehicle stays level)."""


class Multicopter:
    """Point-mass multicopter tracking position/velocity/acceleration setpoints."""

    def __init__(self, cfg: DynamicsConfig, pos_ned_m: np.ndarray, seed: int = 0, yaw_rad: float = 0.0):
        self.cfg = cfg
        self.dt = 1.0 / cfg.rate_hz
        self.t = 0.0
        self.pos = np.array(pos_ned_m, dtype=float)
        self.vel = np.zeros(3)
        self.acc = np.zeros(3)
        self._acc_thrust = np.zeros(3)
        self.yaw = float(yaw_rad)
        self._acc_cmd = np.zeros(3)
        self._vel_int = np.zeros(3)
        self._gust = np.zeros(3)
        self._rng = np.random.default_rng(seed)
        # The estimator's wander draws from a stream of its own, so a calm vehicle's gusts do not move with it.
        self._est_rng = np.random.default_rng([seed, 1])
        # Each error is a seeded noise process low-passed twice with ``est_tau_s``: smooth, as an EKF's error is
        # (a once-filtered process moves in 10 ms steps the controller cannot follow). Rows: position, velocity.
        self._est_std = np.array([[cfg.est_pos_std_m], [cfg.est_vel_std_m_s]])
        self._wander = bool(self._est_std.any())
        self._e_in = np.zeros((2, 3))
        self._e = np.zeros((2, 3))
        if self._wander:  # start from the processes' spread, not from an exact estimate
            self._e_in = np.sqrt(2.0) * self._est_std * self._est_rng.standard_normal((2, 3))
            self._e = self._est_std * self._est_rng.standard_normal((2, 3))
        self._kp_pos = np.array([cfg.pos_p_xy, cfg.pos_p_xy, cfg.pos_p_z])
        self._kp_vel = np.array([cfg.vel_p_xy, cfg.vel_p_xy, cfg.vel_p_z])
        self._ki_vel = np.array([cfg.vel_i_xy, cfg.vel_i_xy, cfg.vel_i_z])
        self._kd_vel = np.array([cfg.vel_d_xy, cfg.vel_d_xy, cfg.vel_d_z])
        # The horizontal demand limit: the tighter of the acceleration limit and the tilt limit.
        self._acc_max_xy = cfg.acc_max_xy_m_s2
        if cfg.tilt_max_deg > 0.0:
            self._acc_max_xy = min(self._acc_max_xy, G_M_S2 * float(np.tan(np.radians(cfg.tilt_max_deg))))
        # Ring buffer of the last ``n`` acceleration commands: the thrust responds to the oldest.
        n_delay = round(cfg.delay_s * cfg.rate_hz)
        self._delay_buf = np.zeros((n_delay, 3)) if n_delay > 0 else None
        self._delay_i = 0

    def state(self) -> VehicleState:
        """The true state: what collisions and metrics are judged on."""
        return VehicleState(self.t, self.pos.copy(), self.vel.copy(), self.acc.copy(), self.yaw)

    def estimate(self) -> VehicleState:
        """The estimated state (PX4's ``vehicle_local_position``): what the controller, the planners and the
        onboard code see; the truth plus the estimator's wander (``est_pos_std_m``, ``est_vel_std_m_s``)."""
        if not self._wander:
            return self.state()
        return VehicleState(self.t, self.pos + self._e[0], self.vel + self._e[1], self.acc.copy(), self.yaw)

    @staticmethod
    def _limit_xy_z(v: np.ndarray, max_xy: float, max_z: float) -> np.ndarray:
        n = float(np.hypot(v[0], v[1]))
        if n > max_xy:
            v = v.copy()
            v[:2] *= max_xy / n
        if abs(v[2]) > max_z:
            v = v.copy()
            v[2] = np.sign(v[2]) * max_z
        return v

    def step(self, pos_sp: np.ndarray, vel_ff: np.ndarray, acc_ff: np.ndarray, yaw_sp: float | None = None) -> None:
        """Advance one integration step toward the setpoint (all local NED; ``yaw_sp`` None holds the heading)."""
        c, dt = self.cfg, self.dt
        if yaw_sp is not None:
            err = (yaw_sp - self.yaw + np.pi) % (2 * np.pi) - np.pi
            rate = float(np.clip(c.yaw_p * err, -c.yaw_rate_max_rad_s, c.yaw_rate_max_rad_s))
            self.yaw = (self.yaw + rate * dt + np.pi) % (2 * np.pi) - np.pi
        pos, vel = (self.pos + self._e[0], self.vel + self._e[1]) if self._wander else (self.pos, self.vel)
        vel_sp = self._limit_xy_z(vel_ff + self._kp_pos * (pos_sp - pos), c.vel_max_xy_m_s, c.vel_max_z_m_s)
        e_v = vel_sp - vel
        acc_sp = acc_ff + self._kp_vel * e_v + self._ki_vel * self._vel_int - self._kd_vel * self._acc_thrust
        limited = self._limit_xy_z(acc_sp, self._acc_max_xy, c.acc_max_z_m_s2)
        # Anti-windup as in PX4: only integrate while the output is not saturated (np.allclose's test, written
        # out: on 3 floats np.allclose costs half of this step's time).
        if limited is acc_sp or all(abs(a - b) <= 1e-8 + 1e-5 * abs(b) for a, b in zip(limited.tolist(),
                                                                                        acc_sp.tolist())):
            self._vel_int += e_v * dt
        # Jerk limit on the demand (if any), the pure delay (if any), then the attitude/thrust lag.
        if c.jerk_max_m_s3 > 0.0:
            step_max = c.jerk_max_m_s3 * dt
            self._acc_cmd += np.clip(limited - self._acc_cmd, -step_max, step_max)
        else:
            self._acc_cmd = np.array(limited, dtype=float)
        acc_in = self._acc_cmd
        if self._delay_buf is not None:
            acc_in = self._delay_buf[self._delay_i].copy()
            self._delay_buf[self._delay_i] = self._acc_cmd
            self._delay_i = (self._delay_i + 1) % len(self._delay_buf)
        alpha = dt / (c.tau_s + dt)
        self._acc_thrust += alpha * (acc_in - self._acc_thrust)
        if c.gust_std_m_s2 > 0.0:
            beta = dt / c.gust_tau_s
            self._gust += -beta * self._gust + c.gust_std_m_s2 * np.sqrt(2 * beta) * self._rng.standard_normal(3)
        if self._wander:
            beta = dt / c.est_tau_s
            # Two equal first-order stages halve the variance: the first runs at sqrt(2) x the std.
            noise = self._est_rng.standard_normal((2, 3)) * np.sqrt(4.0 * beta) * self._est_std
            self._e_in += -beta * self._e_in + noise
            self._e += beta * (self._e_in - self._e)
        self.acc = self._acc_thrust - c.drag_per_s * self.vel + self._gust
        self.vel += self.acc * dt
        self.pos += self.vel * dt
        self.t += dt
