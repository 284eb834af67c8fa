"""Setpoint helpers shared by the simulated rollout and the onboard setpoint stage: what the vehicle is sent for a
plan (:func:`sample`) and where the camera looks (:func:`heading`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.trajectory import Trajectory


@dataclass(frozen=True)
class SetpointConfig:
    """What the setpoint stage feeds forward for its vehicle. PX4's position controller has no drag
    feed-forward, so a vehicle with drag ``k`` /s lags a moving setpoint until its integrator catches up; sending
    ``acc + k vel`` as the acceleration setpoint cancels that, and sampling the plan ``lead_s`` ahead covers the
    thrust response's residual delay. Both come from the vehicle: ``flightstack fit-dynamics`` measures the drag
    from a flight log (docs/decisions.md D59). 0 / 0 sends the plan as it is."""

    drag_ff_per_s: float = field(default=0.0, metadata={"min": 0.0, "max": 5.0})
    lead_s: float = field(default=0.0, metadata={"min": 0.0, "max": 0.5})


def sample(traj: Trajectory, t_s: np.ndarray, cfg: SetpointConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration setpoints (each (n, 3), local NED) for the times ``t_s``."""
    ts = np.asarray(t_s, dtype=float) + cfg.lead_s
    pos, vel, acc = traj.sample(ts, 0), traj.sample(ts, 1), traj.sample(ts, 2)
    if cfg.drag_ff_per_s > 0.0:
        acc = acc + cfg.drag_ff_per_s * vel
    return pos, vel, acc


def heading(flown: Trajectory, pos_ned_m: np.ndarray, stamp_s: float, lookahead_s: float,
            withheld: Trajectory | None = None) -> float | None:
    """The heading setpoint: toward the flown plan's point ``lookahead_s`` ahead, the camera looking where the
    drone goes; None (hold) where that point is under 0.2 m away. There, a ``withheld`` plan (one the planner was
    refused for space the camera has not observed) is looked at instead, toward where it would end, so that the
    camera can observe what kept it from flying (docs/decisions.md D38)."""
    yaw = _toward(flown, pos_ned_m, stamp_s + lookahead_s)
    if yaw is None and withheld is not None:
        yaw = _toward(withheld, pos_ned_m, withheld.end_s)
    return yaw


def _toward(traj: Trajectory, pos_ned_m: np.ndarray, t_s: float) -> float | None:
    ahead = traj.sample(t_s)[0] - np.asarray(pos_ned_m, dtype=float)
    if np.hypot(ahead[0], ahead[1]) < 0.2:
        return None
    return float(np.arctan2(ahead[1], ahead[0]))
