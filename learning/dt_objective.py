"""Phase 2's objective and starting point: the action loss (one mode, or several trained winner-take-all), the
action the runtime flies first, and a DT started from another's weights (docs/decisions.md D32, D33). Training
only: imports torch."""

from __future__ import annotations

import torch
from torch.nn import functional as F

from learning.dt_model import DecisionTransformer


def dt_loss(out: torch.Tensor | tuple[torch.Tensor, ...], act: torch.Tensor, w: torch.Tensor,
            wta_eps: float, mode_weight: float) -> torch.Tensor:
    """Action MSE over the weighted steps; with several modes (``out`` = (actions (B,K,M,9), logits (B,K,M)[,
    costs])), the relaxed winner-take-all MSE plus the classifier's cross-entropy towards the nearest mode. The
    cost head's loss is :func:`cost_loss`."""
    total = w.sum().clamp(min=1.0)
    if isinstance(out, torch.Tensor):
        return (((out - act) ** 2).mean(-1) * w).sum() / total
    pred, logits = out[:2]
    err = ((pred - act[:, :, None]) ** 2).mean(-1)  # (B, K, M)
    best = err.argmin(-1)
    mse = (1 - wta_eps) * err.gather(-1, best[..., None])[..., 0] + wta_eps * err.mean(-1)
    ce = F.cross_entropy(logits.flatten(0, 1), best.flatten(), reduction="none").reshape(w.shape)
    return ((mse + mode_weight * ce) * w).sum() / total


def cost_loss(cost: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The cost head's squared error (B, K, M) against each hypothesis's cost, over the real steps ``mask``
    (B, K): every step has a map, labelled or not."""
    return (((cost - target) ** 2).mean(-1) * mask).sum() / mask.sum().clamp(min=1.0)


def chosen_action(out: torch.Tensor | tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The action the runtime tries first (B, K, 9): the only one, the mode with the highest logit, or with a
    cost head the cheapest (as ``planner.dt.policy`` orders them; it also leaves out unlikely modes)."""
    if isinstance(out, torch.Tensor):
        return out
    pred, score = out[0], (-out[2] if len(out) > 2 else out[1])
    return pred.gather(2, score.argmax(-1)[..., None, None].expand(-1, -1, 1, pred.shape[-1]))[:, :, 0]


@torch.no_grad()
def init_dt_from(model: DecisionTransformer, source: DecisionTransformer, seed: int, noise: float = 1e-2) -> None:
    """Copy ``source``'s weights into ``model``; where ``model`` has more action modes, each mode starts as the
    source's head plus a little noise (so that winner-take-all can pull them apart) and the mode logits at 0."""
    own = model.state_dict()
    src = source.state_dict()
    for name, value in src.items():
        if name.startswith(("head.", "mode_head.", "cost_head.")):
            continue
        if name not in own or own[name].shape != value.shape:
            raise ValueError(f"--init-from: the source DT's {name} has shape {tuple(value.shape)}, this config's "
                             f"{tuple(own[name].shape) if name in own else 'none'}")
        own[name] = value.clone()
    m, ms = model.cfg.action_modes, source.cfg.action_modes
    if ms not in (1, m):
        raise ValueError(f"--init-from: the source DT has {ms} action modes; start from one mode or as many")
    gen = torch.Generator().manual_seed(seed)
    for part in ("weight", "bias"):
        w = src[f"head.{part}"]
        if ms == 1 and m > 1:
            w = w.repeat(m, *([1] * (w.dim() - 1)))
            w = w + noise * w.abs().mean() * torch.randn(w.shape, generator=gen)
        own[f"head.{part}"] = w.clone()
        if m > 1:
            own[f"mode_head.{part}"] = src[f"mode_head.{part}"].clone() if ms == m else torch.zeros_like(
                own[f"mode_head.{part}"])
        if model.cost_head is not None and source.cost_head is not None and ms == m:
            own[f"cost_head.{part}"] = src[f"cost_head.{part}"].clone()  # else this model's own initial head
    model.load_state_dict(own)
