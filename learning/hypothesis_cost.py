"""What each of the DT's hypotheses would cost: the target of its learned cost head (Loquercio et al., "Learning
High-Speed Flight in the Wild", 2021: several hypotheses, a cost per hypothesis trained against privileged
knowledge of the obstacles; docs/decisions.md D68). Here the privilege is the map read exactly, where the DT sees
it only through a frozen autoencoder's latent.

A hypothesis's cost: the clearance the safety gate reads off its step's map (``LocalGrid.clearance``: the distance
to the nearest obstacle surface, a column occupied at any height) at each of ``samples`` points along the planned
quintic, its minimum over the horizon, mapped to ``1 − clearance / clearance_m`` clipped to [0, 1] (0: the plan
keeps ``clearance_m`` from everything mapped; 1: it touches); a hypothesis faster than the safety gate lets fly
(``GateConfig.max_speed_m_s`` within ``check_s``) costs 1 too. Training only (NumPy).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from planner.dt.normalization import Normalization, transform_actions
from planner.localgrid import LocalGrid
from safety.gate import GateConfig

FIELD_FAR_M = 20.0
"""The field is capped here (a window with nothing in it reads this everywhere)."""


@dataclass(frozen=True)
class CostConfig:
    weight: float = field(default=0.5, metadata={"min": 0.0})
    """Weight of the cost head's squared error beside the action loss (costs are in [0, 1])."""
    clearance_m: float = field(default=0.9, metadata={"min": 0.05})
    """A hypothesis that keeps this far from every mapped obstacle costs nothing: the vehicle radius 0.25 m plus
    the largest tracking error PX4 SIH showed in issue 26's table (0.66 m), rounded to 5 cm."""
    samples: int = field(default=10, metadata={"min": 2})
    """Points along each hypothesis's horizon, the first one horizon / samples in."""


def clearance_fields(maps_bits: np.ndarray, obs_shape: tuple[int, int, int], res_m: float,
                     progress: bool = False, chunk: int = 1024) -> np.ndarray:
    """(S, X, Y) float16: each step's window read as the safety gate reads it (``LocalGrid.clearance``): each
    cell centre's distance (m) to the nearest obstacle surface, the column occupied at any height."""
    n = int(np.prod(obs_shape))
    out = np.empty((len(maps_bits), *obs_shape[:2]), np.float16)
    bar = tqdm(total=len(maps_bits), desc="cost fields", disable=not progress, file=sys.stderr, unit="step")
    origin = np.zeros(3)
    for lo in range(0, len(maps_bits), chunk):
        maps = np.unpackbits(maps_bits[lo:lo + chunk], axis=1, count=n).reshape(-1, *obs_shape)
        for i, o in enumerate(maps):
            out[lo + i] = np.minimum(LocalGrid(o, origin, res_m).clearance, FIELD_FAR_M)
        bar.update(len(maps))
    bar.close()
    return out


def _horizontal_coeffs(actions: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """(…, 2, 5): the x and y coefficients of τ¹ … τ⁵ of each raw action (…, 9) a3..a5 (x, then y, then z) flown
    from velocity ``vel`` and acceleration ``acc`` (…, 3, broadcast over the actions' leading axes)."""
    tail = np.asarray(actions, float).reshape(*actions.shape[:-1], 3, 3)[..., :2, :]  # (…, xy, a3..a5)
    lead = (*tail.shape[:-1], 1)
    return np.concatenate([np.broadcast_to(np.asarray(vel, float)[..., :2, None], lead),
                           np.broadcast_to(0.5 * np.asarray(acc, float)[..., :2, None], lead), tail], axis=-1)


def hypothesis_positions(actions: np.ndarray, vel: np.ndarray, acc: np.ndarray, horizon_s: float,
                         samples: int) -> np.ndarray:
    """Horizontal offsets (…, samples, 2) from the start of each raw action (…, 9), at τ = horizon · (1 …
    samples) / samples (see :func:`_horizontal_coeffs`)."""
    tau = horizon_s * np.arange(1, samples + 1) / samples
    powers = tau[:, None] ** np.arange(1, 6)[None]  # (samples, 5): τ, τ², …, τ⁵
    return np.einsum("...ak,sk->...sa", _horizontal_coeffs(actions, vel, acc), powers)


def hypothesis_top_speed(actions: np.ndarray, vel: np.ndarray, acc: np.ndarray, span_s: float,
                         samples: int = 16) -> np.ndarray:
    """The highest horizontal speed (…) of each raw action over its first ``span_s``, at ``samples`` points from
    its start, as the gate samples it."""
    tau = np.linspace(0.0, span_s, samples)
    dpowers = np.arange(1, 6)[None] * tau[:, None] ** np.arange(0, 5)[None]  # d/dτ of τ, …, τ⁵
    v = np.einsum("...ak,sk->...sa", _horizontal_coeffs(actions, vel, acc), dpowers)
    return np.linalg.norm(v, axis=-1).max(axis=-1)


def plan_costs(offsets: np.ndarray, fields: np.ndarray, res_m: float, clearance_m: float) -> np.ndarray:
    """Costs (*L, *E) of paths of horizontal ``offsets`` (*L, *E, samples, 2) from the window centre's cell, each
    read off the field of its own leading index (``fields`` (*L, X, Y)). Points beyond the window read its edge."""
    x, y = fields.shape[-2:]
    lead = fields.shape[:-2]
    flat = fields.reshape(-1, x, y)
    pts = offsets.reshape(len(flat), -1, *offsets.shape[-2:])  # (nL, E, samples, 2)
    ix = np.clip(np.floor(x // 2 + 0.5 + pts[..., 0] / res_m), 0, x - 1).astype(int)
    iy = np.clip(np.floor(y // 2 + 0.5 + pts[..., 1] / res_m), 0, y - 1).astype(int)
    clear = flat[np.arange(len(flat))[:, None, None], ix, iy].astype(float).min(axis=-1)
    return np.clip(1.0 - clear / clearance_m, 0.0, 1.0).reshape(*lead, *offsets.shape[len(lead):-2])


def batch_costs(pred: np.ndarray, target_raw: np.ndarray, fields: np.ndarray, mats: np.ndarray,
                norm: Normalization, res_m: float, cfg: CostConfig) -> np.ndarray:
    """Costs (B, K, M) of the network's hypotheses ``pred`` (B, K, M, 9, network units) of windows seen under
    the symmetries ``mats`` (B, 2, 2), from their steps' raw targets (B, K, 12, the data's own frame) and fields
    (B, K, X, Y)."""
    raw = norm.action_out(pred)
    back = np.broadcast_to(np.swapaxes(mats, -1, -2)[:, None, None], (*pred.shape[:3], 2, 2))
    own = transform_actions(raw, back)  # each hypothesis in the data's frame, where its field lies
    vel, acc = target_raw[:, :, None, 3:6], target_raw[:, :, None, 9:12]
    offsets = hypothesis_positions(own, vel, acc, norm.horizon_s, cfg.samples)  # (B, K, M, samples, 2)
    cost = plan_costs(offsets, fields, res_m, cfg.clearance_m)
    gate = GateConfig()
    too_fast = hypothesis_top_speed(own, vel, acc, min(gate.check_s, norm.horizon_s)) > gate.max_speed_m_s
    return np.where(too_fast, 1.0, cost)  # a plan the gate withholds as too fast costs what a collision does
