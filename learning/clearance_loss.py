"""A clearance loss for the DT (``dt_train.clearance_weight`` > 0; docs/decisions.md D72).

The action loss is a mean-squared error, so where the experts went round an obstacle either way, the mean of their
actions goes into it. Here each predicted plan is rolled out (the quintic from the step's velocity and acceleration,
the vehicle at its cell's centre) and looked up in the step's distance field; points nearer an obstacle than the
margin cost. The distance fields are computed once from the recorded maps (the only privileged input). Training
only: imports torch.
"""

from __future__ import annotations

import sys

import numpy as np
import torch
from scipy import ndimage
from tqdm import tqdm

from learning.train_data import StepData, windows
from planner.dt.normalization import Normalization, transform_maps, transform_xy

FIELD_CAP_M = 2.55
"""Distance fields are kept in whole centimetres as uint8, so they stop at 2.55 m (7× the margin)."""
PLAN_POINTS = 10


def distance_fields(data: StepData, res_m: float, batch: int = 512, progress: bool = False) -> np.ndarray:
    """(S, X, Y) uint8 cm: each cell's distance to the nearest cell occupied at any height of the step's window, less
    half a cell (from the vehicle centre to the obstacle's surface, as the gate's clearance reads it), capped."""
    s, (nx, ny, _) = data.n_steps, data.obs_shape
    out = np.full((s, nx, ny), 255, np.uint8)
    for a in tqdm(range(0, s, batch), desc="distance fields", unit="batch", disable=not progress, file=sys.stderr):
        occ = data.maps(np.arange(a, min(a + batch, s))).max(axis=3) > 0.5
        for j, o in enumerate(occ):
            if o.any():
                d = ndimage.distance_transform_edt(~o) * res_m - res_m / 2
                out[a + j] = np.round(np.clip(d, 0.0, FIELD_CAP_M) * 100).astype(np.uint8)
    return out


def window_fields(fields: np.ndarray, idx: np.ndarray, variant: np.ndarray, mats: np.ndarray) -> torch.Tensor:
    """(B, K, X, Y) float metres: the fields of the window steps ``idx`` (B, K), window b under ``mats[variant[b]]``
    as its maps are (``transform_maps`` about the vehicle's cell)."""
    f = fields[idx].astype(np.float32) / 100.0
    for u in np.unique(variant):
        if u:
            rows = variant == u
            b, k = f[rows].shape[:2]
            f[rows] = transform_maps(f[rows].reshape(b * k, *f.shape[2:], 1), mats[u])[..., 0].reshape(b, k,
                                                                                                      *f.shape[2:])
    return torch.from_numpy(f)


class Clearance:
    """The clearance loss of predicted plans (network units) against their steps' distance fields ``fields``
    (:func:`distance_fields` of ``data``), and its validation figures."""

    def __init__(self, norm: Normalization, res_m: float, margin_m: float, data: StepData, fields: np.ndarray,
                 mats: np.ndarray, check_s: float = 1.5):
        self.to_raw = torch.from_numpy(norm.raw_per_net.astype(np.float32))
        self.t = torch.linspace(norm.horizon_s / PLAN_POINTS, norm.horizon_s, PLAN_POINTS)
        self.early = self.t <= check_s + 1e-6
        self.res_m, self.margin = res_m, margin_m
        self.data, self.fields, self.mats = data, fields, mats

    def points(self, out: torch.Tensor, vel: torch.Tensor, acc: torch.Tensor) -> torch.Tensor:
        """(B, K, T, 2) horizontal plan points (m) from the vehicle: ``out`` (B, K, 9) network actions laid out
        a3..a5 for x, then y, then z; ``vel``, ``acc`` (B, K, 2) the step's."""
        a = (out * self.to_raw).reshape(*out.shape[:2], 3, 3)[..., :2, :]  # (B, K, xy, a3..a5)
        t = self.t
        tail = torch.einsum("bkac,ct->bkta", a, torch.stack([t**3, t**4, t**5]))
        return tail + vel[:, :, None] * t[:, None] + 0.5 * acc[:, :, None] * (t**2)[:, None]

    def lookup(self, field: torch.Tensor, pts: torch.Tensor) -> torch.Tensor:
        """(B, K, T) distance at each point of ``pts`` (B, K, T, 2) in ``field`` (B, K, X, Y), bilinear between
        cell centres (the vehicle at its cell's centre), so that it has a gradient."""
        nx, ny = field.shape[-2:]
        u = (pts[..., 0] / self.res_m + nx // 2).clamp(0, nx - 1.001)
        v = (pts[..., 1] / self.res_m + ny // 2).clamp(0, ny - 1.001)
        i, j = u.floor().long(), v.floor().long()
        fu, fv = u - i, v - j
        flat = field.flatten(2)  # (B, K, X·Y)

        def at(ii: torch.Tensor, jj: torch.Tensor) -> torch.Tensor:
            return torch.gather(flat, 2, ii * ny + jj)

        return ((1 - fu) * (1 - fv) * at(i, j) + fu * (1 - fv) * at(i + 1, j)
                + (1 - fu) * fv * at(i, j + 1) + fu * fv * at(i + 1, j + 1))

    def distances(self, out: torch.Tensor, ends: np.ndarray, variant: np.ndarray) -> torch.Tensor:
        """(B, K, T): each point's distance for the plans ``out`` of the windows ending at ``ends``, window b
        under symmetry ``variant[b]``."""
        idx, _ = windows(self.data, ends, out.shape[1])
        target = raw_targets(self.data, idx, variant, self.mats)
        pts = self.points(out, target[..., 3:5], target[..., 9:11])
        return self.lookup(window_fields(self.fields, idx, variant, self.mats), pts)

    def loss(self, out: torch.Tensor, ends: np.ndarray, variant: np.ndarray, mask: torch.Tensor) -> torch.Tensor:
        """The mean of ((margin − d) / margin)² over the points and the real steps (``mask`` (B, K))."""
        cost = (torch.relu(self.margin - self.distances(out, ends, variant)) / self.margin) ** 2
        return (cost.mean(-1) * mask).sum() / mask.sum().clamp(min=1.0)

    @torch.no_grad()
    def report(self, pred: torch.Tensor, act: torch.Tensor, ends: np.ndarray, mask: torch.Tensor,
               floor_m: float = 0.3) -> dict[str, float]:
        """Validation: the loss, and the share of real steps whose plan has a point nearer than ``floor_m`` in the
        gate's first ``check_s``, for the model's plans and for the expert labels (``act``)."""
        variant = np.zeros(len(ends), int)
        out = {"val_clearance": float(self.loss(pred, ends, variant, mask))}
        for name, a in (("val_too_near", pred), ("label_too_near", act)):
            bad = (self.distances(a, ends, variant)[..., self.early] < floor_m).any(-1).float()
            out[name] = float((bad * mask).sum() / mask.sum().clamp(min=1.0))
        return out


def raw_targets(data: StepData, idx: np.ndarray, variant: np.ndarray, mats: np.ndarray) -> torch.Tensor:
    """(B, K, 12) o_target of the window steps ``idx`` under each window's symmetry, in metres (not normalized)."""
    m = np.repeat(mats[variant][:, None], idx.shape[1], axis=1)
    return torch.from_numpy(transform_xy(data.target[idx], m))
