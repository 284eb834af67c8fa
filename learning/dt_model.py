"""The learned planner's networks (torch; training and export only, never imported onboard).

Phase 1: a 3D-convolutional autoencoder compresses ``o_map`` (100 × 100 × 10, the stack's (x, y, z) layout) to a
latent. Phase 2: a causal GPT-style Decision Transformer over interleaved (RTG, state, action) tokens, state =
linear(latent) ⊕ linear(o_target), predicts the normalized action from each state token (tanh head).
Layout and sizes follow the seed authors' development code (ARCHITECTURE, REFERENCE), with widths from config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import nn
from torch.nn import functional as F


@dataclass(frozen=True)
class AEConfig:
    channels: tuple[int, int, int] = field(default=(8, 16, 32), metadata={"min": 1})
    latent_dim: int = field(default=128, metadata={"min": 8})
    patch: tuple[int, int, int] = field(default=(2, 4, 4), metadata={"min": 1})
    """First layer's kernel = stride over (z, x, y): a patchifying Conv3d."""


@dataclass(frozen=True)
class DTConfig:
    embed_dim: int = field(default=128, metadata={"min": 16})
    n_layer: int = field(default=3, metadata={"min": 1})
    n_head: int = field(default=4, metadata={"min": 1})
    context_len: int = field(default=10, metadata={"min": 1})
    dropout: float = field(default=0.1, metadata={"min": 0.0, "max": 0.9})
    target_dim: int = 12
    action_dim: int = 9


class Patchify(nn.Module):
    """A Conv3d whose kernel equals its stride, computed as reshape + linear: the same function and weights
    count, but ~10× faster to train on the CPU than oneDNN's strided Conv3d backward."""

    def __init__(self, cin: int, cout: int, k: tuple[int, int, int]):
        super().__init__()
        self.k = k
        self.lin = nn.Linear(cin * k[0] * k[1] * k[2], cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C, D, H, W) -> (B, cout, D/kd, H/kh, W/kw)
        b, c, d, h, w = x.shape
        kd, kh, kw = self.k
        x = x.reshape(b, c, d // kd, kd, h // kh, kh, w // kw, kw).permute(0, 2, 4, 6, 1, 3, 5, 7)
        return self.lin(x.reshape(b, d // kd, h // kh, w // kw, -1)).permute(0, 4, 1, 2, 3)


class Unpatchify(nn.Module):
    """The transpose: a ConvTranspose3d with kernel = stride, as linear + reshape."""

    def __init__(self, cin: int, cout: int, k: tuple[int, int, int]):
        super().__init__()
        self.k, self.cout = k, cout
        self.lin = nn.Linear(cin, cout * k[0] * k[1] * k[2])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, d, h, w = x.shape
        kd, kh, kw = self.k
        y = self.lin(x.permute(0, 2, 3, 4, 1)).reshape(b, d, h, w, self.cout, kd, kh, kw)
        return y.permute(0, 4, 1, 5, 2, 6, 3, 7).reshape(b, self.cout, d * kd, h * kh, w * kw)


def _conv_out(n: int) -> int:
    return (n - 1) // 2 + 1  # a 3-wide, stride-2, padding-1 convolution


class MapEncoder(nn.Module):
    """o_map (B, X, Y, Z) in {0, 1} → latent (B, latent_dim)."""

    def __init__(self, cfg: AEConfig, obs_shape: tuple[int, int, int]):
        super().__init__()
        c0, c1, c2 = cfg.channels
        kz, kx, ky = cfg.patch
        x, y, z = obs_shape
        if x % kx or y % ky or z % kz:
            raise ValueError(f"obs_shape {obs_shape} is not divisible by the patch {cfg.patch} (z, x, y)")
        self.grid0 = (z // kz, x // kx, y // ky)
        self.grid2 = tuple(_conv_out(_conv_out(n)) for n in self.grid0)
        self.patch = Patchify(1, c0, cfg.patch)
        self.conv1 = nn.Conv3d(c0, c1, 3, stride=2, padding=1)
        self.conv2 = nn.Conv3d(c1, c2, 3, stride=2, padding=1)
        self.fc = nn.Linear(c2 * math.prod(self.grid2), cfg.latent_dim)

    def forward(self, o_map: torch.Tensor) -> torch.Tensor:
        h = o_map.permute(0, 3, 1, 2).unsqueeze(1)  # (B, 1, Z, X, Y)
        h = F.relu(self.patch(h))
        h = F.relu(self.conv1(h))
        h = F.relu(self.conv2(h))
        return self.fc(h.flatten(1))


class MapDecoder(nn.Module):
    """latent → occupancy logits (B, X, Y, Z)."""

    def __init__(self, cfg: AEConfig, encoder: MapEncoder):
        super().__init__()
        c0, c1, c2 = cfg.channels
        self.c2, self.grid0, self.grid2 = c2, encoder.grid0, encoder.grid2
        self.grid1 = tuple(_conv_out(n) for n in encoder.grid0)
        self.fc = nn.Linear(cfg.latent_dim, c2 * math.prod(self.grid2))
        self.conv2 = nn.Conv3d(c2, c1, 3, padding=1)
        self.conv1 = nn.Conv3d(c1, c0, 3, padding=1)
        self.unpatch = Unpatchify(c0, 1, cfg.patch)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.fc(z)).reshape(-1, self.c2, *self.grid2)
        h = F.relu(self.conv2(F.interpolate(h, size=self.grid1)))
        h = F.relu(self.conv1(F.interpolate(h, size=self.grid0)))
        return self.unpatch(h)[:, 0].permute(0, 2, 3, 1)  # (B, X, Y, Z)


class CausalSelfAttention(nn.Module):
    def __init__(self, cfg: DTConfig):
        super().__init__()
        self.n_head = cfg.n_head
        self.qkv = nn.Linear(cfg.embed_dim, 3 * cfg.embed_dim)
        self.proj = nn.Linear(cfg.embed_dim, cfg.embed_dim)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        b, t, c = x.shape  # (B, T, C)
        q, k, v = self.qkv(x).split(c, dim=2)
        q = q.reshape(b, t, self.n_head, -1).transpose(1, 2)  # (B, H, T, C/H)
        k = k.reshape(b, t, self.n_head, -1).transpose(1, 2)
        v = v.reshape(b, t, self.n_head, -1).transpose(1, 2)
        att = (q @ k.transpose(-2, -1)) / math.sqrt(q.shape[-1]) + bias  # (B, H, T, T)
        att = self.drop(torch.softmax(att, dim=-1))
        return self.drop(self.proj((att @ v).transpose(1, 2).reshape(b, t, c)))


class Block(nn.Module):
    def __init__(self, cfg: DTConfig):
        super().__init__()
        self.ln1 = nn.LayerNorm(cfg.embed_dim)
        self.attn = CausalSelfAttention(cfg)
        self.ln2 = nn.LayerNorm(cfg.embed_dim)
        self.mlp = nn.Sequential(nn.Linear(cfg.embed_dim, 4 * cfg.embed_dim), nn.ReLU(),
                                 nn.Linear(4 * cfg.embed_dim, cfg.embed_dim), nn.Dropout(cfg.dropout))

    def forward(self, x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.ln1(x), bias)
        return x + self.mlp(self.ln2(x))


class DecisionTransformer(nn.Module):
    """(rtg (B,K,1), latent (B,K,L), target (B,K,12), action (B,K,9), mask (B,K)) → action (B,K,9) in (−1, 1).

    Tokens are interleaved R_1, s_1, a_1, …, R_K, s_K, a_K; the action of step k is read from the output at s_k,
    which attends to everything before it but not to a_k. ``mask`` is 1 for real steps, 0 for left padding."""

    def __init__(self, cfg: DTConfig, latent_dim: int):
        super().__init__()
        d = cfg.embed_dim
        self.cfg = cfg
        self.embed_t = nn.Embedding(cfg.context_len, d)
        self.embed_rtg = nn.Linear(1, d)
        self.embed_latent = nn.Linear(latent_dim, d // 2)
        self.embed_target = nn.Linear(cfg.target_dim, d - d // 2)
        self.embed_action = nn.Linear(cfg.action_dim, d)
        self.embed_ln = nn.LayerNorm(d)
        self.drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.n_layer))
        self.ln_f = nn.LayerNorm(d)
        self.head = nn.Linear(d, cfg.action_dim)
        n = 3 * cfg.context_len
        self.register_buffer("causal", torch.tril(torch.ones(n, n, dtype=torch.bool)), persistent=False)

    def forward(self, rtg: torch.Tensor, latent: torch.Tensor, target: torch.Tensor, action: torch.Tensor,
                mask: torch.Tensor) -> torch.Tensor:
        b, k, _ = rtg.shape
        pos = self.embed_t(torch.arange(k, device=rtg.device))[None]  # (1, K, C): window index, not episode step
        state = torch.cat([self.embed_latent(latent), self.embed_target(target)], dim=-1)
        tokens = torch.stack([self.embed_rtg(rtg) + pos, state + pos, self.embed_action(action) + pos], dim=2)
        x = self.drop(self.embed_ln(tokens.reshape(b, 3 * k, -1)))  # (B, 3K, C)
        keep = mask.repeat_interleave(3, dim=1) > 0.5  # (B, 3K)
        allowed = self.causal[: 3 * k, : 3 * k][None] & keep[:, None, :]
        # Padded queries would see nothing at all; let every token see itself so softmax stays finite.
        allowed = allowed | torch.eye(3 * k, dtype=torch.bool, device=rtg.device)[None]
        bias = torch.where(allowed, 0.0, -1e9)[:, None]  # (B, 1, 3K, 3K)
        for blk in self.blocks:
            x = blk(x, bias)
        x = self.ln_f(x).reshape(b, k, 3, -1)[:, :, 1]  # the state tokens
        return torch.tanh(self.head(x))
