"""Fit the simulated vehicle's thrust response and drag to a flight log (``flightstack fit-dynamics``).

The vehicle of :mod:`sim.dynamics` is flown from the log's first state by the log's own setpoints, with the
controller gains and limits of a base preset, and the three parameters the gains cannot say are chosen to make its
velocity match the logged one (least mean squared error over the flight): the thrust time constant ``tau_s``, the
pure thrust delay ``delay_s`` (whole controller steps, as the sim rounds it) and the linear drag ``drag_per_s``.

The search is a grid, then two finer grids around the best point (:data:`STAGES`): deterministic, bounded in time,
and each grid flies all its candidates at once (:func:`velocity_cost` steps them as one array). The batch flight
repeats :meth:`sim.dynamics.Multicopter.step` for many vehicles (no gusts, no yaw); the tests check that the two
agree. Setpoint fields that are NaN are unused as in PX4's ``PositionControl``: no position term on an axis without
a position setpoint, no feed-forward where the velocity or acceleration is NaN, and no velocity loop on an axis
with neither a position nor a velocity setpoint. The log is assumed to start near rest (the flight starts with the
logged position and velocity, a settled thrust and an empty integrator).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import yaml

from control.setpoints import SetpointConfig
from core.config import to_dict
from sim.dynamics import G_M_S2, DynamicsConfig
from sim.logs import FlightLog, LogError, resample

MIN_DURATION_S = 5.0
MIN_SPEED_M_S = 0.2
"""The fastest the logged vehicle must move: below it drag and lag leave no trace in the velocity."""
TAU_RANGE_S = (0.0, 0.6)
DELAY_RANGE_S = (0.0, 0.3)
DRAG_RANGE_PER_S = (0.0, 3.0)
STAGES = ((0.05, 2, 0.25), (0.01, 1, 0.05), (0.002, 1, 0.01))
"""Grid spacing per stage: tau (s), delay (controller steps), drag (/s). Stage 1 spans the ranges; each later stage
spans one spacing of the stage before on either side of its best point."""
MAX_MOVES = 8
"""How often a stage's grid may move toward a best point on its edge before the next stage starts."""
_LAG_STEP_S = 0.005


@dataclass(frozen=True)
class Inputs:
    """The log's setpoints on the controller grid, NaN fields turned into masks (each (n, 3))."""

    pos_sp: np.ndarray
    pos_on: np.ndarray
    vel_ff: np.ndarray
    acc_ff: np.ndarray
    loop_on: np.ndarray

    @classmethod
    def of(cls, log: FlightLog) -> Inputs:
        pos_on = np.isfinite(log.pos_sp)
        return cls(np.nan_to_num(log.pos_sp), pos_on.astype(float), np.nan_to_num(log.vel_sp),
                   np.nan_to_num(log.acc_sp), (pos_on | np.isfinite(log.vel_sp)).astype(float))


def _limit(v: np.ndarray, max_xy: float, max_z: float) -> np.ndarray:
    """:meth:`Multicopter._limit_xy_z` for the columns of ``v`` (3, K)."""
    n = np.hypot(v[0], v[1])
    scale = np.where(n > max_xy, max_xy / np.maximum(n, 1e-300), 1.0)
    out = np.empty_like(v)
    np.multiply(v[:2], scale, out=out[:2])
    np.clip(v[2], -max_z, max_z, out=out[2])
    return out


def fly_batch(cfg: DynamicsConfig, log: FlightLog, tau_s: np.ndarray, delay_steps: np.ndarray,
              drag_per_s: np.ndarray, keep: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Fly K vehicles (``cfg`` with each candidate's tau, delay in steps and drag) through ``log`` (already on the
    controller grid); returns each one's mean squared velocity error against the log (K,) and, with ``keep``,
    their positions and velocities (2, K, n, 3)."""
    c, dt = cfg, 1.0 / cfg.rate_hz
    inp = Inputs.of(log)
    k_n, n = len(tau_s), len(log.t_s)
    # Vehicles are columns: each state is (3, K), so the per-axis gains are (3, 1) and sums over axes are cheap.
    kp_pos = np.array([[c.pos_p_xy], [c.pos_p_xy], [c.pos_p_z]])
    kp_vel = np.array([[c.vel_p_xy], [c.vel_p_xy], [c.vel_p_z]])
    ki_vel = np.array([[c.vel_i_xy], [c.vel_i_xy], [c.vel_i_z]])
    kd_vel = np.array([[c.vel_d_xy], [c.vel_d_xy], [c.vel_d_z]])
    acc_max_xy = c.acc_max_xy_m_s2
    if c.tilt_max_deg > 0.0:
        acc_max_xy = min(acc_max_xy, G_M_S2 * float(np.tan(np.radians(c.tilt_max_deg))))
    alpha = dt / (np.asarray(tau_s, float) + dt)
    drag = np.asarray(drag_per_s, float)
    delay = np.asarray(delay_steps, int)
    slots = int(delay.max()) + 1
    cols = np.arange(k_n)
    pos = np.repeat(log.pos[0][:, None], k_n, axis=1)
    vel = np.repeat(log.vel[0][:, None], k_n, axis=1)
    thrust = drag * vel
    vel_int = np.zeros((3, k_n))
    acc_cmd = thrust.copy()
    # Ring buffer of the last commands, filled with the settled command so a delayed vehicle starts settled too.
    buf = np.repeat(acc_cmd[None], slots, axis=0)
    cost = np.zeros(k_n)
    out = np.empty((2, k_n, n, 3)) if keep else None
    step_max = c.jerk_max_m_s3 * dt
    pos_sp, pos_on, vel_ff = inp.pos_sp[:, :, None], inp.pos_on[:, :, None], inp.vel_ff[:, :, None]
    acc_ff, loop_on, vel_log = inp.acc_ff[:, :, None], inp.loop_on[:, :, None], log.vel[:, :, None]
    for k in range(n - 1):
        if out is not None:
            out[0, :, k], out[1, :, k] = pos.T, vel.T
        on = loop_on[k]
        vel_sp = _limit(vel_ff[k] + pos_on[k] * kp_pos * (pos_sp[k] - pos), c.vel_max_xy_m_s, c.vel_max_z_m_s)
        e_v = (vel_sp - vel) * on
        acc_sp = acc_ff[k] + (kp_vel * e_v + ki_vel * vel_int - kd_vel * thrust) * on
        limited = _limit(acc_sp, acc_max_xy, c.acc_max_z_m_s2)
        # PX4's anti-windup, with Multicopter.step's closeness test: integrate only while unsaturated.
        free = np.all(np.abs(limited - acc_sp) <= 1e-8 + 1e-5 * np.abs(acc_sp), axis=0)
        vel_int += e_v * (dt * free)
        if step_max > 0.0:
            acc_cmd = acc_cmd + np.clip(limited - acc_cmd, -step_max, step_max)
        else:
            acc_cmd = limited
        buf[k % slots] = acc_cmd
        acc_in = buf[(k - delay) % slots, :, cols].T
        thrust += alpha * (acc_in - thrust)
        vel += (thrust - drag * vel) * dt
        pos += vel * dt
        err = vel - vel_log[k + 1]
        cost += err[0] * err[0] + err[1] * err[1] + err[2] * err[2]
    if out is not None:
        out[0, :, n - 1], out[1, :, n - 1] = pos.T, vel.T
    return cost / (n - 1), out


@dataclass(frozen=True)
class Fit:
    """The fitted vehicle and how it and the logged vehicle track."""

    cfg: DynamicsConfig
    at_bound: tuple[str, ...]
    """Parameters that ended on an edge of their search range (the fit may lie outside it)."""
    report: dict


def _grid(lo: float, hi: float, centre: float, half: float, step: float) -> np.ndarray:
    a, b = max(lo, centre - half), min(hi, centre + half)
    return np.unique(np.round(np.arange(a, b + step / 2, step), 6))


def _lag_rms(t: np.ndarray, flown: np.ndarray, ref: np.ndarray, lo_s: float, hi_s: float) -> dict:
    """RMS distance (cm) of ``flown`` from ``ref`` at the same times and the shift of ``ref`` in [lo, hi] s that
    best aligns the two (least mean squared distance): positive = ``flown`` lags ``ref``."""
    ok = np.all(np.isfinite(ref), axis=1)
    if ok.sum() < 2:
        return {"rms_cm": None, "lag_s": None}
    t, flown, ref = t[ok], flown[ok], ref[ok]
    rms = float(np.sqrt(np.mean(np.sum((flown - ref) ** 2, axis=1))))
    best, lag = np.inf, 0.0
    for shift in np.arange(lo_s, hi_s + 1e-9, _LAG_STEP_S):
        shifted = np.column_stack([np.interp(t - shift, t, ref[:, i]) for i in range(3)])
        cost = float(np.mean(np.sum((flown - shifted) ** 2, axis=1)))
        if cost < best:
            best, lag = cost, float(shift)
    return {"rms_cm": round(100 * rms, 2), "lag_s": round(lag, 3)}


def _inner_edge(v: float, grid: np.ndarray, bounds: tuple[float, float]) -> bool:
    """``v`` is an end of ``grid`` that is not an end of the search range."""
    return bool((v <= grid[0] and grid[0] > bounds[0] + 1e-9) or (v >= grid[-1] and grid[-1] < bounds[1] - 1e-9))


def check_log(log: FlightLog) -> None:
    """Refuse a log the fit cannot use: too short, or without motion."""
    if log.duration_s < MIN_DURATION_S:
        raise LogError(f"log too short: {log.duration_s:.1f} s of setpoints and state (at least "
                       f"{MIN_DURATION_S:g} s)")
    if float(np.max(np.linalg.norm(log.vel, axis=1))) < MIN_SPEED_M_S:
        raise LogError(f"no motion in the log: the vehicle never reaches {MIN_SPEED_M_S:g} m/s")
    if not np.any(np.isfinite(log.pos_sp) | np.isfinite(log.vel_sp) | np.isfinite(log.acc_sp)):
        raise LogError("no usable setpoints in the log (all NaN)")


def fit_dynamics(log: FlightLog, base: DynamicsConfig) -> Fit:
    """Fit tau, delay and drag of ``base`` to ``log`` (any sample times: resampled onto ``base.rate_hz``)."""
    started = time.perf_counter()
    log = resample(log, base.rate_hz)
    check_log(log)
    rate = base.rate_hz
    d_max = round(DELAY_RANGE_S[1] * rate)
    best = ((TAU_RANGE_S[0] + TAU_RANGE_S[1]) / 2, d_max // 2, (DRAG_RANGE_PER_S[0] + DRAG_RANGE_PER_S[1]) / 2)
    # Stage 1 spans the whole ranges; each later one a spacing of the stage before on either side of its best.
    halves = ((TAU_RANGE_S[1], d_max, DRAG_RANGE_PER_S[1]), *STAGES[:-1])
    for (tau_step, d_step, drag_step), (tau_half, d_half, drag_half) in zip(STAGES, halves):
        # tau and delay trade against each other along a ridge: while the best point lies on an edge of the grid
        # (not the range's), the grid moves there and the stage repeats.
        for _ in range(MAX_MOVES):
            taus = _grid(*TAU_RANGE_S, best[0], tau_half, tau_step)
            delays = np.arange(max(0, best[1] - d_half), min(d_max, best[1] + d_half) + 1, d_step)
            drags = _grid(*DRAG_RANGE_PER_S, best[2], drag_half, drag_step)
            tt, dd, gg = (a.ravel() for a in np.meshgrid(taus, delays, drags, indexing="ij"))
            cost, _ = fly_batch(base, log, tt, dd, gg)
            i = int(np.argmin(cost))
            best = (float(tt[i]), int(dd[i]), float(gg[i]))
            if not (_inner_edge(best[0], taus, TAU_RANGE_S) or _inner_edge(best[1], delays, (0, d_max))
                    or _inner_edge(best[2], drags, DRAG_RANGE_PER_S)):
                break
    tau, d_steps, drag = best
    # The fitted vehicle is calm: gusts are a disturbance the log's own flight had or not, not the vehicle's.
    cfg = dataclasses.replace(base, tau_s=round(tau, 4), delay_s=round(d_steps / rate, 4), drag_per_s=round(drag, 4),
                              gust_std_m_s2=0.0)
    # The lower ends (0) are where the parameters themselves end; an upper end reached says the range was short.
    at_bound = tuple(name for name, v, hi in (("tau_s", tau, TAU_RANGE_S[1]), ("delay_s", d_steps / rate,
                                                                               DELAY_RANGE_S[1]),
                                              ("drag_per_s", drag, DRAG_RANGE_PER_S[1])) if v >= hi - 1e-9)
    cost, out = fly_batch(cfg, log, np.array([tau]), np.array([d_steps]), np.array([drag]), keep=True)
    sim_pos, sim_vel = out[0, 0], out[1, 0]
    fit_vs_log = _lag_rms(log.t_s, sim_pos, log.pos, -0.5, 0.5)
    report = {
        "duration_s": round(log.duration_s, 3),
        "rate_hz": rate,
        "samples": len(log.t_s),
        "fitted": {"tau_s": cfg.tau_s, "delay_s": cfg.delay_s, "drag_per_s": cfg.drag_per_s},
        "at_bound": list(at_bound),
        "fit_vs_log": {"vel_rms_m_s": round(float(np.sqrt(cost[0])), 4),
                       "vel_max_m_s": round(float(np.max(np.linalg.norm(sim_vel - log.vel, axis=1))), 4),
                       "pos_rms_cm": fit_vs_log["rms_cm"], "lag_s": fit_vs_log["lag_s"]},
        "log_vs_setpoints": _lag_rms(log.t_s, log.pos, log.pos_sp, 0.0, 1.0),
        "fit_vs_setpoints": _lag_rms(log.t_s, sim_pos, log.pos_sp, 0.0, 1.0),
        "fit_s": round(time.perf_counter() - started, 2),
    }
    return Fit(cfg, at_bound, report)


def preset_yaml(cfg: DynamicsConfig, comment: str, setpoints: SetpointConfig | None = None) -> str:
    """A preset file (``config/dynamics/<name>.yaml`` layout) for ``cfg``, headed by ``comment`` (each line becomes
    a YAML comment). Its ``setpoints:`` feed forward the vehicle's own drag (``cfg.drag_per_s``) with ``setpoints``'
    lead (default: none)."""
    lead = setpoints.lead_s if setpoints is not None else 0.0
    feed = SetpointConfig(drag_ff_per_s=cfg.drag_per_s, lead_s=lead)
    head = "".join(f"# {line}\n" if line else "#\n" for line in comment.splitlines())
    return head + yaml.safe_dump({"dynamics": to_dict(cfg), "setpoints": to_dict(feed)}, sort_keys=False,
                                 default_flow_style=False)
