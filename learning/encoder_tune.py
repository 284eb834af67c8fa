"""The map encoder trained with the action loss (``dt_train.encoder_lr`` > 0; docs/decisions.md D69).

Phase 1 trains the encoder to reconstruct the map; the DT then learns on its frozen latents, which may not say
what the action needs (validation recall 0.66, precision 0.31). Here the fine-tune lets the action loss reach the
encoder through the newest step of each context window (its map encoded afresh, with gradient); the older steps
keep their frozen latents from the cache, which keeps a training step within the CPU budget (encoding all K maps
of 64 windows forward and backward takes ~0.6 s here, the newest alone ~0.08 s). An anchor keeps each fresh latent
near its frozen one (the decoder is not kept with a model, so reconstruction cannot be the auxiliary loss), so
that the older steps' latents still match what the encoder now gives. Training only: imports torch.
"""

from __future__ import annotations

import numpy as np
import torch

from learning.dt_model import MapEncoder
from learning.train_data import StepData
from planner.dt.normalization import transform_maps


def fresh_latents(enc: MapEncoder, data: StepData, steps: np.ndarray, variant: np.ndarray,
                  mats: np.ndarray) -> torch.Tensor:
    """The encoder's latents (B, L) of the maps of ``steps`` (B,), each seen under symmetry ``mats[variant]``."""
    maps = data.maps(steps)
    for u in np.unique(variant):
        if u:
            maps[variant == u] = transform_maps(maps[variant == u], mats[u])
    return enc(torch.from_numpy(maps))


def anchor_loss(fresh: torch.Tensor, frozen: torch.Tensor) -> torch.Tensor:
    """The fresh latents' squared drift from the frozen ones, relative to the frozen latents' mean square."""
    return ((fresh - frozen) ** 2).mean() / (frozen**2).mean().clamp(min=1e-8)
