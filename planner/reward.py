"""The seed paper's reward and N-step return-to-go.

r_t = number of occupied cells (i, j, k) of o_map with ‖(i, j, k) − (w/2, h/2, d/2)‖ < δ (cells); more obstacles
near the drone means a more direct, less conservative flight. G_t^N = r_t + … + r_{t+N−1}.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

DELTA_CELLS = 20.0


@lru_cache(maxsize=8)
def _mask(shape: tuple[int, int, int], delta_cells: float) -> np.ndarray:
    w, h, d = shape
    i, j, k = np.meshgrid(np.arange(w), np.arange(h), np.arange(d), indexing="ij")
    dist = np.sqrt((i - w / 2) ** 2 + (j - h / 2) ** 2 + (k - d / 2) ** 2)
    mask = dist < delta_cells
    mask.setflags(write=False)
    return mask


def reward(o_map: np.ndarray, delta_cells: float = DELTA_CELLS) -> int:
    """Occupied cells strictly within ``delta_cells`` of the window centre (w/2, h/2, d/2)."""
    return int(np.count_nonzero(np.asarray(o_map, dtype=bool) & _mask(tuple(o_map.shape), float(delta_cells))))


def n_step_rtg(rewards: np.ndarray, n: int | None) -> np.ndarray:
    """G_t = Σ_{k<N} r_{t+k}, truncated at the episode end; ``n=None`` gives the whole-episode return-to-go."""
    r = np.asarray(rewards, dtype=float)
    if r.ndim != 1:
        raise ValueError(f"rewards must be 1-D, got shape {r.shape}")
    if n is None:
        return np.cumsum(r[::-1])[::-1].copy()
    if n < 1:
        raise ValueError(f"n must be >= 1 or None, got {n}")
    c = np.concatenate([[0.0], np.cumsum(r)])
    end = np.minimum(np.arange(len(r)) + n, len(r))
    return c[end] - c[:len(r)]
