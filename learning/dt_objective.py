"""Phase 2's objective and starting point: the action loss and a DT started from another's weights
(docs/decisions.md D33). Training only: imports torch."""

from __future__ import annotations

import torch

from learning.dt_model import DecisionTransformer


def dt_loss(out: torch.Tensor, act: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Action MSE over the weighted steps (B, K)."""
    return (((out - act) ** 2).mean(-1) * w).sum() / w.sum().clamp(min=1.0)


@torch.no_grad()
def init_dt_from(model: DecisionTransformer, source: DecisionTransformer) -> None:
    """Copy ``source``'s weights into ``model``; they must have the same shapes."""
    own = model.state_dict()
    for name, value in source.state_dict().items():
        if name not in own or own[name].shape != value.shape:
            raise ValueError(f"--init-from: the source DT's {name} has shape {tuple(value.shape)}, this config's "
                             f"{tuple(own[name].shape) if name in own else 'none'}")
        own[name] = value.clone()
    model.load_state_dict(own)
