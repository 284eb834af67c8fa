"""Reference setpoint streams for measuring how the simulated vehicle tracks, beside PX4 SIH (docs/decisions.md D58).

Each stream is made as :mod:`sim.rollout` makes setpoints: every 0.5 s a 2 s quintic is planned from the commanded
state (the previous plan's state at that moment, never the vehicle's) to the state the reference path has 2 s later,
and it is sampled into position + velocity + acceleration setpoints at 50 Hz, at 1.5 m altitude (NED z = -1.5).

The paths (all start and end at rest; speeds change at ``RAMP_M_S2``, the fallback's braking rate):

- ``slalom_0.8`` / ``slalom_1.2``: a sinusoid y = 0.75 m sin(2 pi x / 6 m) over x in [0, 18] m (three periods,
  weaving between pillars 3 m apart as in the grid worlds), flown at 0.8 or 1.2 m/s along the path, then a stop;
- ``stop_and_go_1.0``: three 3 m legs north at 1 m/s, each followed by a 4 s stop.

:func:`track` flies one through :class:`sim.dynamics.Multicopter` and gives the figures of D58's table;
:func:`write_log` flies one and saves the flight as a log :mod:`sim.fit` can fit the vehicle to.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner import quintic
from planner.trajectory import Trajectory
from sim.dynamics import DynamicsConfig, Multicopter
from sim.logs import FlightLog, save_npz

SETPOINT_HZ = 50.0
PLAN_PERIOD_S = 0.5
PLAN_HORIZON_S = 2.0
ALTITUDE_M = 1.5
RAMP_M_S2 = 1.5
SETTLE_S = 4.0
"""Time the stream holds the final stop (the overshoot there is measured in it)."""
SLALOM_AMPLITUDE_M = 0.75
SLALOM_WAVELENGTH_M = 6.0
SLALOM_LENGTH_M = 18.0
_PATH_DT = 0.001
_LAG_MAX_S = 1.0
_LAG_STEP_S = 0.005


@dataclass(frozen=True, eq=False)
class Stop:
    """Where the path comes to rest: the point, the horizontal direction of the motion into it, and when."""

    point: np.ndarray
    direction: np.ndarray
    arrive_s: float
    leave_s: float
    """When the path moves on (the stream's end for the last stop)."""


@dataclass(frozen=True, eq=False)
class Reference:
    """A setpoint stream at ``SETPOINT_HZ``: times (n,) from 0 and position, velocity, acceleration (n, 3) NED."""

    name: str
    t_s: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    stops: tuple[Stop, ...]


@dataclass(frozen=True)
class TrackFigures:
    """How a vehicle tracked a reference: D58's table columns."""

    rms_cm: float
    """RMS of the distance between the vehicle and the position setpoint of the same moment."""
    max_cm: float
    lag_s: float
    """The time shift of the reference that best aligns it with the flown path (least mean squared distance)."""
    overshoot_cm: float
    """The largest distance the vehicle passed a stop point along the motion into it, over the stops."""
    overshoot_per_stop_cm: tuple[float, ...]


def _legs_profile(legs: list[tuple[float, float, float]]) -> tuple[np.ndarray, np.ndarray, list[tuple]]:
    """Arc length s(t) on a 1 ms grid for legs (length m, speed m/s, stop after it s), each a trapezoid in speed;
    returns t, s and per leg its (arrival, departure) times."""
    a = RAMP_M_S2
    t_parts, s_parts, marks = [], [], []
    t0 = s0 = 0.0
    for length, speed, dwell in legs:
        ramp_t, ramp_d = speed / a, speed * speed / (2 * a)
        if length < 2 * ramp_d:
            raise ValueError(f"leg of {length} m too short to reach {speed} m/s at {a} m/s^2")
        cruise_t = (length - 2 * ramp_d) / speed
        dur = 2 * ramp_t + cruise_t
        tau = np.arange(0.0, dur + dwell, _PATH_DT)
        s = np.where(tau < ramp_t, 0.5 * a * tau**2,
                     np.where(tau < ramp_t + cruise_t, ramp_d + speed * (tau - ramp_t),
                              length - 0.5 * a * np.clip(dur - tau, 0.0, None) ** 2))
        t_parts.append(t0 + tau)
        s_parts.append(s0 + s)
        marks.append((t0 + dur, t0 + dur + dwell))
        t0, s0 = t0 + dur + dwell, s0 + length
    return np.concatenate(t_parts), np.concatenate(s_parts), marks


def _slalom_table() -> tuple[np.ndarray, np.ndarray]:
    """x along the slalom and the arc length to it (trapezoidal rule on a 0.09 mm grid)."""
    k = 2 * np.pi / SLALOM_WAVELENGTH_M
    x = np.linspace(0.0, SLALOM_LENGTH_M, 200_001)
    dsdx = np.hypot(1.0, SLALOM_AMPLITUDE_M * k * np.cos(k * x))
    return x, np.concatenate([[0.0], np.cumsum(0.5 * (dsdx[1:] + dsdx[:-1]) * np.diff(x))])


def _slalom_xy(s: np.ndarray) -> np.ndarray:
    """Points (n, 2) of the slalom at arc lengths ``s``."""
    x, arc = _slalom_table()
    xs = np.interp(s, arc, x)
    return np.stack([xs, SLALOM_AMPLITUDE_M * np.sin(2 * np.pi / SLALOM_WAVELENGTH_M * xs)], axis=1)


def _stream(name: str, t: np.ndarray, xy: np.ndarray, marks: list[tuple]) -> Reference:
    """Plans and samples the stream for a path given as points (n, 2) on the 1 ms grid ``t``."""
    end_t = float(t[-1])
    path = np.column_stack([xy, np.full(len(t), -ALTITUDE_M)])
    path_v = np.gradient(path, _PATH_DT, axis=0)
    path_a = np.gradient(path_v, _PATH_DT, axis=0)

    def at(arr: np.ndarray, when: float) -> np.ndarray:
        return np.array([np.interp(when, t, arr[:, i]) for i in range(3)])

    per_plan = round(PLAN_PERIOD_S * SETPOINT_HZ)
    n = int(end_t * SETPOINT_HZ) + 1
    ts = np.arange(n) / SETPOINT_HZ
    pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    traj = Trajectory.hold(0.0, path[0])
    for j0 in range(0, n, per_plan):
        t_k = ts[j0]
        head = quintic.head_from_state(*traj.state(t_k))
        goal_t = min(t_k + PLAN_HORIZON_S, end_t)
        tail = quintic.solve_boundary(head, at(path, goal_t), at(path_v, goal_t), at(path_a, goal_t),
                                      PLAN_HORIZON_S)
        traj = Trajectory.single(t_k, quintic.from_head_tail(head, tail), PLAN_HORIZON_S, "reference")
        sl = slice(j0, min(j0 + per_plan, n))
        pos[sl], vel[sl], acc[sl] = (traj.sample(ts[sl], d) for d in range(3))
    stops = []
    for arrive, leave in marks:
        i = int(np.searchsorted(t, arrive - 0.05))
        d = path_v[i, :2] / np.linalg.norm(path_v[i, :2])
        stops.append(Stop(at(path, arrive), np.array([d[0], d[1], 0.0]), arrive, min(leave, end_t)))
    return Reference(name, ts, pos, vel, acc, tuple(stops))


def slalom(speed_m_s: float) -> Reference:
    t, s, marks = _legs_profile([(float(_slalom_table()[1][-1]), speed_m_s, SETTLE_S)])
    return _stream(f"slalom_{speed_m_s:g}", t, _slalom_xy(s), marks)


def stop_and_go(speed_m_s: float = 1.0, leg_m: float = 3.0, legs: int = 3, stop_s: float = 4.0) -> Reference:
    if stop_s < PLAN_HORIZON_S + 1.0:
        raise ValueError("a stop shorter than the plan horizon + 1 s leaves no time to measure the overshoot")
    t, s, marks = _legs_profile([(leg_m, speed_m_s, stop_s if i < legs - 1 else SETTLE_S) for i in range(legs)])
    return _stream(f"stop_and_go_{speed_m_s:g}", t, np.column_stack([s, np.zeros_like(s)]), marks)


def references() -> list[Reference]:
    """The three of D58: slalom at 0.8 and 1.2 m/s, stop-and-go at 1 m/s."""
    return [slalom(0.8), slalom(1.2), stop_and_go(1.0)]


def fly(reference: Reference, cfg: DynamicsConfig, seed: int = 0) -> np.ndarray:
    """The vehicle's true positions (n, 3) at the stream's sample times, each sample held until the next as the
    rollout holds them (the vehicle starts at rest at the stream's first point)."""
    dyn = Multicopter(cfg, reference.pos[0], seed=seed)
    sp_every = max(round(cfg.rate_hz / SETPOINT_HZ), 1)
    out = np.empty_like(reference.pos)
    for j in range(len(reference.t_s)):
        out[j] = dyn.pos
        p, v, a = reference.pos[j], reference.vel[j], reference.acc[j]
        for _ in range(sp_every):
            dyn.step(p, v, a)
    return out


def figures(reference: Reference, flown: np.ndarray) -> TrackFigures:
    """The table's figures for positions ``flown`` (n, 3) at the reference's sample times."""
    err = np.linalg.norm(flown - reference.pos, axis=1)
    t = reference.t_s
    best, lag = np.inf, 0.0
    for shift in np.arange(0.0, _LAG_MAX_S + 1e-9, _LAG_STEP_S):
        shifted = np.stack([np.interp(t - shift, t, reference.pos[:, i]) for i in range(3)], axis=1)
        cost = float(np.mean(np.sum((flown - shifted) ** 2, axis=1)))
        if cost < best:
            best, lag = cost, float(shift)
    per_stop = []
    for stop in reference.stops:
        # From just before the path arrives until the stream starts to move on (it plans 2 s ahead).
        m = (t >= stop.arrive_s - 1.0) & (t <= max(stop.leave_s - PLAN_HORIZON_S, stop.arrive_s))
        if stop is reference.stops[-1]:
            m = t >= stop.arrive_s - 1.0
        past = (flown[m] - stop.point) @ stop.direction
        per_stop.append(round(100 * max(float(past.max()), 0.0), 2))
    return TrackFigures(round(100 * float(np.sqrt(np.mean(err**2))), 2), round(100 * float(err.max()), 2),
                        round(lag, 3), max(per_stop), tuple(per_stop))


def track(reference: Reference, cfg: DynamicsConfig, seed: int = 0) -> TrackFigures:
    """Fly ``reference`` with vehicle ``cfg`` and measure it."""
    return figures(reference, fly(reference, cfg, seed))


def flight_log(reference: Reference, cfg: DynamicsConfig, seed: int = 0) -> FlightLog:
    """Fly ``reference`` as :func:`fly` does and record every integration step: the setpoint in force over the
    step and the vehicle's estimated position and velocity at its start, as PX4 logs them (a
    :class:`sim.logs.FlightLog`)."""
    dyn = Multicopter(cfg, reference.pos[0], seed=seed)
    sp_every = max(round(cfg.rate_hz / SETPOINT_HZ), 1)
    n = len(reference.t_s) * sp_every
    pos, vel = np.empty((n, 3)), np.empty((n, 3))
    k = 0
    for j in range(len(reference.t_s)):
        p, v, a = reference.pos[j], reference.vel[j], reference.acc[j]
        for _ in range(sp_every):
            est = dyn.estimate()  # what PX4 logs as vehicle_local_position
            pos[k], vel[k] = est.pos_ned_m, est.vel_ned_m_s
            dyn.step(p, v, a)
            k += 1
    held = np.repeat(np.arange(len(reference.t_s)), sp_every)
    return FlightLog(np.arange(n) / cfg.rate_hz, reference.pos[held], reference.vel[held], reference.acc[held],
                     pos, vel)


def write_log(reference: Reference, cfg: DynamicsConfig, path: Path | str, seed: int = 0) -> Path:
    """Fly ``reference`` and save the flight as a ``.npz`` log (format: :mod:`sim.logs`); returns the file."""
    return save_npz(flight_log(reference, cfg, seed), path)
