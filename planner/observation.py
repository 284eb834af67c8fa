"""The planner's observation: the local occupancy window and the paper's 12-value target vector.

The window is ``shape`` cells (default 100 × 100 × 10 at 0.1 m) in NED axes, snapped to the world grid, with the
vehicle inside cell ``shape // 2`` (cell (50, 50, 5)). The local target is the point toward the goal at most a
horizon away that still fits inside the window (with a margin).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class ObservationConfig:
    shape: tuple[int, int, int] = field(default=(100, 100, 10), metadata={"min": 4})
    res_m: float = field(default=0.1, metadata={"min": 0.01, "max": 1.0})
    horizon_m: float = field(default=4.5, metadata={"min": 0.5})
    """Local target distance cap (EGO-Planner's planning horizon is 7.5 m; our window is ±5 m)."""
    window_margin_m: float = field(default=0.3, metadata={"min": 0.0})
    """The local target stays this far inside the window's faces."""
    target_speed_m_s: float = field(default=0.8, metadata={"min": 0.05, "max": 5.0})
    """Speed of the target velocity in o_target, toward the local target (the paper's 0.8 m/s)."""


def window_origin(pos_ned_m: np.ndarray, shape: tuple[int, int, int], res_m: float) -> np.ndarray:
    """World position (m) of the lower corner of cell (0, 0, 0) of the window centred on ``pos_ned_m``."""
    cell = np.floor(np.asarray(pos_ned_m, dtype=float) / res_m)
    return (cell - np.asarray(shape) // 2) * res_m


def local_target(pos_ned_m: np.ndarray, goal_ned_m: np.ndarray, cfg: ObservationConfig) -> np.ndarray:
    """The point on the segment toward the goal, at most ``horizon_m`` away and inside the window."""
    pos = np.asarray(pos_ned_m, dtype=float)
    delta = np.asarray(goal_ned_m, dtype=float) - pos
    dist = float(np.linalg.norm(delta))
    if dist < 1e-9:
        return pos.copy()
    u = delta / dist
    half = np.asarray(cfg.shape) * cfg.res_m / 2.0 - cfg.window_margin_m - cfg.res_m  # the vehicle is off-centre
    with np.errstate(divide="ignore"):
        fit = np.where(np.abs(u) > 1e-9, np.maximum(half, 0.0) / np.abs(u), np.inf)
    reach = min(dist, cfg.horizon_m, float(fit.min()))
    return pos + reach * u


@dataclass(frozen=True, eq=False)
class Observation:
    """What a planner sees at one 2 Hz step."""

    stamp_s: float
    o_map: np.ndarray
    """(nx, ny, nz) uint8, 1 = occupied; NED axes; the vehicle is inside cell shape // 2."""
    map_origin_ned_m: np.ndarray
    """World position of the lower corner of cell (0, 0, 0)."""
    map_res_m: float
    pos_ned_m: np.ndarray
    """Reference position the new plan starts from (the current setpoint, or the vehicle if it has strayed)."""
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    goal_ned_m: np.ndarray
    local_target_ned_m: np.ndarray
    target_vel_ned_m_s: np.ndarray
    yaw_rad: float | None = None
    """The vehicle's heading (the forward camera's), from north toward east; None where not known."""
    o_known: np.ndarray | None = None
    """(nx, ny, nz) bool, same window as ``o_map``: the cell has been observed (a return in it or a ray through
    it). None where the map source knows everything (the oracle). Not a model input: the safety gate's."""
    o_struck: np.ndarray | None = None
    """(nx, ny, nz) bool, same window: the cell has held a camera return since it entered the map, whatever rays
    crossed it since (``RollingVoxelMap.struck_window``). None for the oracle. Not a model input: the safety gate's
    (``gate.check_struck``)."""
    derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    """What is computed from this observation once per plan step and shared by whoever asks (its local grid, its
    map with the struck cells): a ``dataclasses.replace`` copy starts with none."""

    @property
    def o_target(self) -> np.ndarray:
        """The paper's 12 values: target − position, velocity, target velocity, acceleration (each x, y, z)."""
        return np.concatenate([self.local_target_ned_m - self.pos_ned_m, self.vel_ned_m_s,
                               self.target_vel_ned_m_s, self.acc_ned_m_s2])


def with_struck(obs: Observation) -> Observation:
    """The observation whose map also holds every cell that has held a camera return (``o_struck``): the map the
    safety gate and the DT runtime's guide judge plans on; the same object for the same observation,
    and ``obs`` itself where there is nothing to add."""
    if obs.o_struck is None:
        return obs
    merged = obs.derived.get("struck")
    if merged is None:
        merged = replace(obs, o_map=obs.o_map | obs.o_struck, o_struck=None)
        obs.derived["struck"] = merged
    return merged


def target_velocity(pos_ned_m: np.ndarray, target_ned_m: np.ndarray, speed_m_s: float) -> np.ndarray:
    """The target velocity of ``o_target``: ``speed_m_s`` from the position toward the local target (zero on it)."""
    delta = np.asarray(target_ned_m, dtype=float) - np.asarray(pos_ned_m, dtype=float)
    n = float(np.linalg.norm(delta))
    return delta / n * speed_m_s if n > 1e-6 else np.zeros(3)


def build_observation(stamp_s: float, o_map: np.ndarray, map_origin_ned_m: np.ndarray, pos_ned_m: np.ndarray,
                      vel_ned_m_s: np.ndarray, acc_ned_m_s2: np.ndarray, goal_ned_m: np.ndarray,
                      cfg: ObservationConfig, yaw_rad: float | None = None,
                      o_known: np.ndarray | None = None, o_struck: np.ndarray | None = None) -> Observation:
    """Assemble an observation: local target and target velocity from the reference state and the goal."""
    if o_map.shape != tuple(cfg.shape):
        raise ValueError(f"o_map has shape {o_map.shape}, expected {tuple(cfg.shape)}")
    for name, layer in (("o_known", o_known), ("o_struck", o_struck)):
        if layer is not None and layer.shape != o_map.shape:
            raise ValueError(f"{name} has shape {layer.shape}, o_map {o_map.shape}")
    pos = np.asarray(pos_ned_m, dtype=float)
    target = local_target(pos, goal_ned_m, cfg)
    target_vel = target_velocity(pos, target, cfg.target_speed_m_s)
    return Observation(float(stamp_s), o_map, np.asarray(map_origin_ned_m, dtype=float), cfg.res_m, pos,
                       np.asarray(vel_ned_m_s, dtype=float), np.asarray(acc_ned_m_s2, dtype=float),
                       np.asarray(goal_ned_m, dtype=float), target, target_vel,
                       None if yaw_rad is None else float(yaw_rad), o_known, o_struck)
