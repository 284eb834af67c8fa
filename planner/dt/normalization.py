"""The DT's input normalization (stored in the card) and the plane symmetries the runtime's symmetric retries
and training's augmentation both use: numpy only, onboard."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from planner import quintic


@dataclass(frozen=True)
class Normalization:
    """Everything the runtime needs to turn raw quantities into network inputs and back (stored in the card)."""

    target_mean: np.ndarray
    target_std: np.ndarray
    action_length_m: float
    action_scale: np.ndarray
    """(9,) per-coefficient divisor after the horizon normalization, so that actions fit tanh's range."""
    horizon_s: float
    rtg_scale: float
    """Reward cells per RTG unit (the user's ``--rtg`` is the N-step return / rtg_scale)."""
    rtg_norm: float
    """Network input = RTG (user units) / rtg_norm."""

    def target_in(self, target: np.ndarray) -> np.ndarray:
        return ((target - self.target_mean) / self.target_std).astype(np.float32)

    def action_in(self, action: np.ndarray) -> np.ndarray:
        """Raw (…, 9) coefficients → network units, clipped inside tanh's range."""
        scale = np.tile(quintic.tail_scale(self.horizon_s, self.action_length_m), 3)
        return np.clip(action * scale / self.action_scale, -0.999, 0.999).astype(np.float32)

    @property
    def raw_per_net(self) -> np.ndarray:
        """(9,) raw coefficient per network unit, unclipped (what :meth:`action_out` multiplies by)."""
        return self.action_scale / np.tile(quintic.tail_scale(self.horizon_s, self.action_length_m), 3)

    def action_out(self, net: np.ndarray) -> np.ndarray:
        return np.asarray(net, dtype=np.float64) * self.raw_per_net

    def rtg_in(self, rtg_user: np.ndarray | float) -> np.ndarray:
        return (np.asarray(rtg_user, dtype=np.float32) / self.rtg_norm).astype(np.float32)

    def to_json(self) -> dict[str, Any]:
        return {"target_mean": self.target_mean.tolist(), "target_std": self.target_std.tolist(),
                "action_length_m": self.action_length_m, "action_scale": self.action_scale.tolist(),
                "horizon_s": self.horizon_s, "rtg_scale": self.rtg_scale, "rtg_norm": self.rtg_norm}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Normalization:
        return cls(np.asarray(d["target_mean"], float), np.asarray(d["target_std"], float),
                   float(d["action_length_m"]), np.asarray(d["action_scale"], float), float(d["horizon_s"]),
                   float(d["rtg_scale"]), float(d["rtg_norm"]))


def symmetries() -> np.ndarray:
    """The 8 rotations and reflections of the horizontal plane as 2 × 2 matrices (identity first). The dynamics,
    the window (square, the vehicle at its centre cell) and the reward are all invariant under them, so each
    recorded step stands for 8 consistent examples."""
    mats = []
    for swap in (False, True):
        for sx in (1, -1):
            for sy in (1, -1):
                m = np.array([[0, 1], [1, 0]]) if swap else np.eye(2, dtype=int)
                mats.append(np.diag([sx, sy]) @ m)
    return np.array(mats)


def transform_maps(maps: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Maps (B, X, Y, Z) under one plane symmetry ``m``, about the vehicle's cell shape // 2: cell offset o moves
    to m·o, and cells pushed past an edge wrap round (they are 5 m out, far beyond δ). A test checks all 8 against
    the window of the transformed world, cell for cell. A transpose and per-axis reversals, 1.6–2.7× faster than
    a 2-D gather."""
    swap = m[0, 0] == 0
    sx, sy = (m[0, 1], m[1, 0]) if swap else (m[0, 0], m[1, 1])
    y = np.swapaxes(maps, 1, 2) if swap else maps
    if sx < 0:
        y = np.take(y, (-np.arange(y.shape[1])) % y.shape[1], axis=1)  # offset o → −o about cell X // 2
    if sy < 0:
        y = np.take(y, (-np.arange(y.shape[2])) % y.shape[2], axis=2)
    return np.ascontiguousarray(y)


def transform_xy(v: np.ndarray, mats: np.ndarray) -> np.ndarray:
    """Apply one matrix per row to every (x, y) pair of ``v`` (…, 3k): the target vector's four 3-vectors, or
    the action's rows a_k = (x, y, z) after regrouping (see :func:`transform_actions`)."""
    out = np.array(v, dtype=np.float32, copy=True)
    for k in range(0, v.shape[-1], 3):
        xy = v[..., k:k + 2]
        out[..., k:k + 2] = np.einsum("...ij,...j->...i", mats, xy)
    return out


def transform_actions(action: np.ndarray, mats: np.ndarray) -> np.ndarray:
    """Actions (…, 9) laid out a3..a5 for x, then y, then z: rotate each coefficient's (x, y) pair."""
    a = np.asarray(action, dtype=np.float32)
    per_coeff = a.reshape(*a.shape[:-1], 3, 3).swapaxes(-1, -2).reshape(*a.shape[:-1], 9)  # (a3 xyz, a4 xyz, a5 xyz)
    moved = transform_xy(per_coeff, mats)
    return moved.reshape(*a.shape[:-1], 3, 3).swapaxes(-1, -2).reshape(*a.shape[:-1], 9)
