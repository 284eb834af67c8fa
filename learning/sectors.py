"""Which way a label heads: the sector of its end point about the way to the local target (``dt.action_modes``
> 1, docs/decisions.md D84). Hypothesis m of the DT learns the labels of sector m, so that the model's hypotheses
go different ways by construction. Training only: imports torch."""

from __future__ import annotations

import math

import numpy as np
import torch

from learning.clearance_loss import raw_targets
from learning.train_data import StepData, windows
from planner.dt.normalization import Normalization


def end_points(act: torch.Tensor, target: torch.Tensor, norm: Normalization) -> torch.Tensor:
    """(B, K, 2) where the plans ``act`` (B, K, 9, network units) end at the horizon, horizontally from the vehicle,
    from each step's raw target vector ``target`` (B, K, 12: velocity 3:6, acceleration 9:12)."""
    t = float(norm.horizon_s)
    a = (act * torch.from_numpy(norm.raw_per_net.astype(np.float32))).reshape(*act.shape[:2], 3, 3)[..., :2, :]
    tail = a @ torch.tensor([t**3, t**4, t**5])
    return tail + target[..., 3:5] * t + 0.5 * target[..., 9:11] * t**2


def sector_of(end: torch.Tensor, way: torch.Tensor, modes: int, sector_deg: float) -> torch.Tensor:
    """(B, K) long: the sector (0..modes−1, the middle one straight along ``way``) of the directions ``end``
    (B, K, 2), counted from ``way`` (B, K, 2); beyond the outer sectors' edges, the outer sectors."""
    ang = torch.atan2(way[..., 0] * end[..., 1] - way[..., 1] * end[..., 0], (way * end).sum(-1))
    s = torch.round(ang / math.radians(sector_deg)).long() + (modes - 1) // 2
    return s.clamp(0, modes - 1)


class Sectors:
    """The sectors of the expert labels of training windows (network units), seen under each window's symmetry."""

    def __init__(self, norm: Normalization, data: StepData, mats: np.ndarray, modes: int, sector_deg: float):
        self.norm, self.data, self.mats, self.modes, self.sector_deg = norm, data, mats, modes, sector_deg

    def of(self, act: torch.Tensor, ends: np.ndarray, variant: np.ndarray) -> torch.Tensor:
        """(B, K) long: each window step's label's sector."""
        idx, _ = windows(self.data, ends, act.shape[1])
        target = raw_targets(self.data, idx, variant, self.mats).float()
        return sector_of(end_points(act, target, self.norm), target[..., 0:2], self.modes, self.sector_deg)
