"""What a model's map latent says about the obstacles: a linear probe (``flightstack probe``).

The DT sees each map only through its encoder's latent. The probe fits ridge regressions from the latent to what a
planner needs from the map — the free distance along 16 horizontal rays from the vehicle and its clearance — on
the steps of some worlds, and scores them (R²) on the steps of others; a small MLP beside each ridge tells whether
the features hold the targets at all, not only linearly. Beside it, the same probe on the map itself
(occupancy over the window's height, average-pooled) and on the latent of an untrained encoder of the same shape:
a trained latent that reads no better than an untrained one has learned nothing a planner could use from
reconstruction (docs/decisions.md D71). Training tooling: imports torch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from learning.dt_model import MapEncoder
from learning.train_data import StepData, split_by_world

N_RAYS = 16
RAY_STEP_M = 0.05
LAMBDAS = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)
"""Ridge strengths tried (on standardized features, per sample), the best picked on held-back training worlds."""


def obstacle_targets(occ2d: np.ndarray, res_m: float, reach_m: float, clear_cap_m: float) -> np.ndarray:
    """(N, N_RAYS + 1): each map's free distance from the window centre along ``N_RAYS`` horizontal rays (capped at
    ``reach_m``) and its clearance (distance to the nearest occupied cell centre, capped at ``clear_cap_m``).
    ``occ2d`` (N, X, Y) bool: occupied at any height of the window."""
    _, nx, ny = occ2d.shape
    s = np.arange(1, int(reach_m / RAY_STEP_M) + 1) * RAY_STEP_M
    ang = np.arange(N_RAYS) * 2 * np.pi / N_RAYS
    ix = np.clip(np.floor(nx / 2 + np.cos(ang)[:, None] * s / res_m).astype(int), 0, nx - 1)
    iy = np.clip(np.floor(ny / 2 + np.sin(ang)[:, None] * s / res_m).astype(int), 0, ny - 1)
    hit = occ2d[:, ix, iy]  # (N, rays, samples)
    first = np.where(hit.any(axis=2), s[np.argmax(hit, axis=2)], reach_m)
    cx = (np.arange(nx) + 0.5 - nx / 2) * res_m
    cy = (np.arange(ny) + 0.5 - ny / 2) * res_m
    r = np.hypot(cx[:, None], cy[None, :])
    clear = np.minimum(np.where(occ2d, r, np.inf).min(axis=(1, 2)), clear_cap_m)
    return np.concatenate([first, clear[:, None]], axis=1)


def pooled(occ2d: np.ndarray, cell: int) -> np.ndarray:
    """(N, ⌊X/cell⌋·⌊Y/cell⌋): the share of occupied columns in each ``cell`` × ``cell`` block (a window's
    remainder past the last whole block left out)."""
    n, nx, ny = occ2d.shape
    bx, by = nx // cell, ny // cell
    blocks = occ2d[:, :bx * cell, :by * cell].reshape(n, bx, cell, by, cell)
    return blocks.mean(axis=(2, 4)).reshape(n, -1)


def ridge_r2(x_fit: np.ndarray, y_fit: np.ndarray, x_test: np.ndarray, y_test: np.ndarray,
             tune_frac: float = 0.2) -> tuple[np.ndarray, float]:
    """R² per target column on the test rows of a ridge fit on the fit rows (features standardized on the fit
    rows); its strength is the one of ``LAMBDAS`` scoring best on the fit rows' last ``tune_frac``, refit on all."""
    mu, sd = x_fit.mean(0), x_fit.std(0) + 1e-6
    ym = y_fit.mean(0)

    def solve(x: np.ndarray, y: np.ndarray, lam: float) -> np.ndarray:
        z = (x - mu) / sd
        return np.linalg.solve(z.T @ z + lam * len(z) * np.eye(z.shape[1]), z.T @ (y - ym))

    def r2(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
        err = ((x - mu) / sd @ w + ym - y) ** 2
        return 1.0 - err.sum(0) / np.maximum(((y - y.mean(0)) ** 2).sum(0), 1e-12)

    cut = int(len(x_fit) * (1 - tune_frac))
    lam = max(LAMBDAS, key=lambda la: r2(x_fit[cut:], y_fit[cut:], solve(x_fit[:cut], y_fit[:cut], la)).mean())
    return r2(x_test, y_test, solve(x_fit, y_fit, lam)), lam


def mlp_r2(x_fit: np.ndarray, y_fit: np.ndarray, x_test: np.ndarray, y_test: np.ndarray, seed: int = 0,
           steps: int = 3000, hidden: int = 256) -> np.ndarray:
    """R² per target column on the test rows of a two-hidden-layer MLP fit on the fit rows (Adam, standardized
    features and targets): whether the features hold the targets at all, not only linearly."""
    mu, sd = x_fit.mean(0), x_fit.std(0) + 1e-6
    ym, ys = y_fit.mean(0), y_fit.std(0) + 1e-6
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(x_fit.shape[1], hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, hidden),
                              torch.nn.ReLU(), torch.nn.Linear(hidden, y_fit.shape[1]))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    x = torch.from_numpy(((x_fit - mu) / sd).astype(np.float32))
    y = torch.from_numpy(((y_fit - ym) / ys).astype(np.float32))
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        b = torch.from_numpy(rng.integers(0, len(x), 256))
        loss = ((net(x[b]) - y[b]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = net(torch.from_numpy(((x_test - mu) / sd).astype(np.float32))).numpy() * ys + ym
    return 1.0 - ((pred - y_test) ** 2).sum(0) / np.maximum(((y_test - y_test.mean(0)) ** 2).sum(0), 1e-12)


@torch.no_grad()
def _encode(enc: MapEncoder, maps: np.ndarray, batch: int = 256) -> np.ndarray:
    return np.concatenate([enc(torch.from_numpy(maps[a:a + batch])).numpy() for a in range(0, len(maps), batch)])


def probe(model_dir: Path, data: StepData, res_m: float, n_steps: int = 20000, val_fraction: float = 0.2,
          seed: int = 0, reach_m: float = 4.5, clear_cap_m: float = 2.0) -> dict[str, Any]:
    """The probe's report: R² (mean over the rays, and of the clearance) of each feature set on the test worlds."""
    from core.config import from_dict
    from learning.dt_model import AEConfig
    from learning.export import TORCH_WEIGHTS, load_torch_model

    enc, _ = load_torch_model(model_dir)
    ae_cfg = from_dict(AEConfig, torch.load(Path(model_dir) / TORCH_WEIGHTS, weights_only=False)["ae"])
    torch.manual_seed(seed)
    untrained = MapEncoder(ae_cfg, data.obs_shape).eval()
    fit_idx, test_idx = split_by_world(data, val_fraction, seed)
    rng = np.random.default_rng(seed)
    n_test = max(int(n_steps * val_fraction), 1)
    fit_idx = np.sort(rng.choice(fit_idx, min(n_steps - n_test, len(fit_idx)), replace=False))
    test_idx = np.sort(rng.choice(test_idx, min(n_test, len(test_idx)), replace=False))
    rows: dict[str, dict[str, Any]] = {}
    feats: dict[str, list[np.ndarray]] = {}
    targets = []
    for idx in (fit_idx, test_idx):
        maps = data.maps(idx)
        occ2d = maps.max(axis=3) > 0.5
        targets.append(obstacle_targets(occ2d, res_m, reach_m, clear_cap_m))
        for name, f in (("latent (the model's encoder)", _encode(enc, maps)),
                        ("latent (an untrained encoder)", _encode(untrained, maps)),
                        ("map pooled 1 m", pooled(occ2d, max(round(1.0 / res_m), 1))),
                        ("map pooled 0.5 m", pooled(occ2d, max(round(0.5 / res_m), 1)))):
            feats.setdefault(name, []).append(f)
    for name, (x_fit, x_test) in feats.items():
        r2, lam = ridge_r2(x_fit, targets[0], x_test, targets[1])
        r2_mlp = mlp_r2(x_fit, targets[0], x_test, targets[1], seed)
        rows[name] = {"features": int(x_fit.shape[1]), "lambda": lam, "r2_rays": round(float(r2[:N_RAYS].mean()), 4),
                      "r2_clearance": round(float(r2[N_RAYS]), 4),
                      "mlp_r2_rays": round(float(r2_mlp[:N_RAYS].mean()), 4),
                      "mlp_r2_clearance": round(float(r2_mlp[N_RAYS]), 4)}
    y = targets[1]
    return {"model": str(model_dir), "data_digest": data.digest, "steps_fit": len(fit_idx), "steps_test": len(test_idx),
            "seed": seed, "reach_m": reach_m, "clear_cap_m": clear_cap_m,
            "test_targets": {"ray_mean_m": round(float(y[:, :N_RAYS].mean()), 3),
                             "ray_blocked_frac": round(float((y[:, :N_RAYS] < reach_m).mean()), 3),
                             "clearance_mean_m": round(float(y[:, N_RAYS].mean()), 3)},
            "rows": rows}
