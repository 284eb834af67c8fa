"""Phase 2's objective and starting point: the action loss (one action, or several hypotheses each trained on the
labels of its sector), the action the runtime flies first, and a DT started from another's weights
(docs/decisions.md D33, D84). Training only: imports torch."""

from __future__ import annotations

import torch
from torch.nn import functional as F

from learning.dt_model import DecisionTransformer

Output = torch.Tensor | tuple[torch.Tensor, ...]
"""The DT's output: actions (B,K,9), or hypotheses (B,K,M,9) and their logits (B,K,M), and with a cost head their
costs (B,K,M)."""


def dt_loss(out: Output, act: torch.Tensor, w: torch.Tensor, sector: torch.Tensor | None = None,
            mode_weight: float = 0.0) -> torch.Tensor:
    """Action MSE over the weighted steps (B, K); with several hypotheses, the MSE of the hypothesis of each
    label's ``sector`` (B, K) plus ``mode_weight`` × the logits' cross-entropy toward that sector."""
    total = w.sum().clamp(min=1.0)
    if isinstance(out, torch.Tensor):
        return (((out - act) ** 2).mean(-1) * w).sum() / total
    if sector is None:
        raise ValueError("several hypotheses are trained on their labels' sectors: pass sector")
    pred, logits = out[0], out[1]
    mse = ((pred.gather(2, sector[..., None, None].expand(-1, -1, 1, pred.shape[-1]))[:, :, 0] - act) ** 2).mean(-1)
    ce = F.cross_entropy(logits.flatten(0, 1), sector.flatten(), reduction="none").reshape(w.shape)
    return ((mse + mode_weight * ce) * w).sum() / total


def chosen_action(out: Output) -> torch.Tensor:
    """The action the runtime tries first (B, K, 9): the only one, or the hypothesis of the highest logit."""
    if isinstance(out, torch.Tensor):
        return out
    pred, logits = out[0], out[1]
    return pred.gather(2, logits.argmax(-1)[..., None, None].expand(-1, -1, 1, pred.shape[-1]))[:, :, 0]


def cost_loss(out: Output, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The cost head's squared error (B, K, M) toward each hypothesis's ``target`` cost, over the real steps
    (``mask`` (B, K))."""
    return (((out[2] - target) ** 2).mean(-1) * mask).sum() / mask.sum().clamp(min=1.0)


def hypotheses(out: Output) -> torch.Tensor:
    """Every action the output offers (B, K, M, 9); M = 1 for a one-action DT."""
    return out[:, :, None] if isinstance(out, torch.Tensor) else out[0]


@torch.no_grad()
def init_dt_from(model: DecisionTransformer, source: DecisionTransformer, seed: int = 0,
                 noise: float = 1e-2) -> None:
    """Copy ``source``'s weights into ``model``; they must have the same shapes, except that a model with several
    hypotheses may start from a one-action source: each hypothesis starts as its head plus a little noise, the
    logits at 0."""
    own = model.state_dict()
    src = source.state_dict()
    m, ms = model.cfg.action_modes, source.cfg.action_modes
    if ms not in (1, m):
        raise ValueError(f"--init-from: the source DT has {ms} hypotheses, this config {m}; start from one or as many")
    for name, value in src.items():
        if ms == 1 and m > 1 and name.startswith("head."):
            gen = torch.Generator().manual_seed(seed)
            value = value.repeat(m, *([1] * (value.dim() - 1)))
            value = value + noise * value.abs().mean() * torch.randn(value.shape, generator=gen)
        if name not in own or own[name].shape != value.shape:
            raise ValueError(f"--init-from: the source DT's {name} has shape {tuple(value.shape)}, this config's "
                             f"{tuple(own[name].shape) if name in own else 'none'}")
        own[name] = value.clone()
    if ms == 1 and m > 1:
        own["mode_head.weight"].zero_()
        own["mode_head.bias"].zero_()
    model.load_state_dict(own)
