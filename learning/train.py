"""`flightstack train`: phase 1 trains the map autoencoder, phase 2 the Decision Transformer on frozen latents.

Deterministic for a seed (batches are drawn from ``default_rng([seed, step])``, so a resumed run draws the same
batches as an uninterrupted one). Checkpoints every ``checkpoint_every`` steps; re-running the command resumes.
Training only: imports torch.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F
from tqdm import tqdm

from learning.clearance_loss import Clearance, distance_fields
from learning.dt_model import AEConfig, DecisionTransformer, DTConfig, MapDecoder, MapEncoder
from learning.dt_objective import dt_loss, init_dt_from
from learning.latents import encode_cached
from learning.onpolicy_data import OnPolicyTrainConfig
from learning.train_data import (
    StepData,
    fit_normalization,
    fit_rtg_norm,
    load_many,
    map_res_m,
    split_by_world,
    window_inputs,
)
from planner.dt.card import ModelCard
from planner.dt.normalization import Normalization, symmetries, transform_maps


@dataclass(frozen=True)
class AETrainConfig:
    steps: int = field(default=4000, metadata={"min": 1})
    batch: int = field(default=64, metadata={"min": 1})
    lr: float = field(default=1e-3, metadata={"min": 0.0})
    pos_weight: float = field(default=4.0, metadata={"min": 0.0})
    """BCE weight of occupied cells (they are a few percent of the window)."""
    near_gain: float = field(default=4.0, metadata={"min": 0.0})
    near_radius_m: float = field(default=2.0, metadata={"min": 0.01})
    """Every cell's BCE weight is 1 + near_gain · exp(−r² / 2 near_radius²), r its horizontal distance from the
    vehicle: the next 2 s of flight reach ~1.6 m, so the latent should get the near field right first."""
    val_every: int = field(default=250, metadata={"min": 1})


@dataclass(frozen=True)
class DTTrainConfig:
    steps: int = field(default=20000, metadata={"min": 1})
    batch: int = field(default=64, metadata={"min": 1})
    lr: float = field(default=1e-4, metadata={"min": 0.0})
    weight_decay: float = field(default=1e-4, metadata={"min": 0.0})
    warmup_steps: int = field(default=1000, metadata={"min": 0})
    grad_clip: float = field(default=0.25, metadata={"min": 0.0})
    val_every: int = field(default=500, metadata={"min": 1})
    clearance_weight: float = field(default=0.0, metadata={"min": 0.0})
    """Weight of the clearance loss (learning/clearance_loss.py, D72): predicted plans nearer an obstacle of the
    step's map than ``clearance_margin_m`` cost; 0 = off."""
    clearance_margin_m: float = field(default=0.5, metadata={"min": 0.01})
    """The vehicle's radius plus the p99 clearance PX4's tracking costs (0.243 m, D59); 0.35 (the gate's floor and
    half a cell) let the model's plans creep along obstacles (D72)."""


@dataclass(frozen=True)
class TrainConfig:
    seed: int = 0
    n_step: int | None = field(default=2, metadata={"min": 1})
    """N of the N-step RTG; null = whole-episode return-to-go (the ablation's 'w/o N-step')."""
    val_fraction: float = field(default=0.15, metadata={"min": 0.0, "max": 0.9})
    on_policy: OnPolicyTrainConfig = field(default_factory=OnPolicyTrainConfig)  # collect --on-policy's records
    augment: bool = True
    """Train on all 8 rotations and reflections of each step (planner/dt/normalization.symmetries)."""
    reward_progress_per_m: float = field(default=1000.0, metadata={"min": 0.0})
    """Reward cells per metre a step brings the drone nearer the goal, added to the paper's count (D38), so that
    the RTG moves the speed; 0: the paper's reward alone. A fine-tune (``--init-from``) with another value than its
    source refits the RTG divisor."""
    rtg_scale: float = field(default=100.0, metadata={"min": 1e-6})
    """Reward cells per RTG unit: ``--rtg 1`` asks for 100 occupied cells within δ over the next N steps."""
    action_length_m: float = field(default=1.6, metadata={"min": 0.01})
    """Length scale of the coefficient normalization (0.8 m/s × 2 s)."""
    threads: int = field(default=2, metadata={"min": 1})
    flush_denormal: bool = False
    """Flush denormal floats to zero (CPU FTZ/DAZ). As the autoencoder trains, its backward pass fills with
    denormals, which make its late steps about 3× slower on the CPU (docs/decisions.md D27). Off by default to
    match the shipped model, trained without it."""
    checkpoint_every: int = field(default=1000, metadata={"min": 1})
    ae: AEConfig = field(default_factory=AEConfig)
    ae_train: AETrainConfig = field(default_factory=AETrainConfig)
    dt: DTConfig = field(default_factory=DTConfig)
    dt_train: DTTrainConfig = field(default_factory=DTTrainConfig)


def _save(path: Path, obj: dict[str, Any]) -> None:
    torch.save(obj, tmp := path.with_name(path.name + ".tmp"))
    tmp.replace(path)


def _load(path: Path) -> dict[str, Any] | None:
    return torch.load(path, weights_only=False) if path.exists() else None


def cell_radius_m(obs_shape: tuple[int, int, int], res_m: float) -> np.ndarray:
    """(X, Y, 1) horizontal distance of each cell centre from the vehicle (the window centre)."""
    x, y, _ = obs_shape
    cx = (np.arange(x) + 0.5 - x / 2) * res_m
    cy = (np.arange(y) + 0.5 - y / 2) * res_m
    return np.hypot(cx[:, None], cy[None, :])[..., None]


def near_weights(obs_shape: tuple[int, int, int], res_m: float, gain: float, radius_m: float) -> np.ndarray:
    """(X, Y, 1) BCE weights, 1 far away and 1 + gain at the vehicle."""
    r = cell_radius_m(obs_shape, res_m)
    return (1.0 + gain * np.exp(-(r**2) / (2 * radius_m**2))).astype(np.float32)


def train_autoencoder(data: StepData, tr: np.ndarray, va: np.ndarray, cfg: TrainConfig, ckpt: Path,
                      progress: bool, mats: np.ndarray, res_m: float = 0.1) -> tuple[MapEncoder, list[dict]]:
    """Phase 1. Returns the trained (then frozen) encoder and the loss history."""
    torch.manual_seed(cfg.seed)
    enc = MapEncoder(cfg.ae, data.obs_shape)
    dec = MapDecoder(cfg.ae, enc)
    params = list(enc.parameters()) + list(dec.parameters())
    opt = torch.optim.Adam(params, lr=cfg.ae_train.lr)
    state = _load(ckpt)
    step, history = 0, []
    if state:
        enc.load_state_dict(state["enc"]), dec.load_state_dict(state["dec"]), opt.load_state_dict(state["opt"])
        step, history = state["step"], state["history"]
    tc = cfg.ae_train
    pos_weight = torch.tensor(tc.pos_weight)
    weight = torch.from_numpy(near_weights(data.obs_shape, res_m, tc.near_gain, tc.near_radius_m))
    near = torch.from_numpy(cell_radius_m(data.obs_shape, res_m) <= tc.near_radius_m)
    bar = tqdm(total=tc.steps, initial=step, desc="phase 1: autoencoder", disable=not progress, file=sys.stderr)
    while step < tc.steps:
        rng = np.random.default_rng([cfg.seed, 1, step])
        maps = data.maps(rng.choice(tr, tc.batch))
        v = rng.integers(0, len(mats), tc.batch)  # each map under its own symmetry
        for u in np.unique(v):
            maps[v == u] = transform_maps(maps[v == u], mats[u])
        x = torch.from_numpy(maps)
        loss = F.binary_cross_entropy_with_logits(dec(enc(x)), x, weight=weight, pos_weight=pos_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        if step % tc.val_every == 0 or step == tc.steps:
            val = _ae_val(enc, dec, data, va, pos_weight, weight, near)
            history.append({"step": step, "train": loss.item(), **val})
            bar.set_postfix(loss=f"{loss.item():.4f}", val=f"{history[-1].get('val', float('nan')):.4f}")
        if step % cfg.checkpoint_every == 0 or step == tc.steps:
            _save(ckpt, {"enc": enc.state_dict(), "dec": dec.state_dict(), "opt": opt.state_dict(), "step": step,
                         "history": history})
        bar.update()
    bar.close()
    enc.eval()
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc, history


@torch.no_grad()
def _ae_val(enc: MapEncoder, dec: MapDecoder, data: StepData, va: np.ndarray, pw: torch.Tensor,
            weight: torch.Tensor, near: torch.Tensor) -> dict:
    """Validation loss, and recall / precision of occupied cells over the window and within the near field
    (r ≤ near_radius_m)."""
    if len(va) == 0:
        return {}
    idx = va[np.linspace(0, len(va) - 1, min(256, len(va))).astype(int)]
    x = torch.from_numpy(data.maps(idx))
    logits = dec(enc(x))
    occ, hit = x > 0.5, logits > 0
    out = {"val": float(F.binary_cross_entropy_with_logits(logits, x, weight=weight, pos_weight=pw))}
    for name, region in (("", torch.ones_like(near)), ("_near", near)):
        o, h = occ & region, hit & region
        out[f"val_recall{name}"] = float((h & o).sum() / o.sum().clamp(min=1))
        out[f"val_precision{name}"] = float((h & o).sum() / h.sum().clamp(min=1))
    return out


def _dt_batch(*args: Any, **kw: Any) -> tuple[torch.Tensor, ...]:
    """:func:`learning.train_data.window_inputs` as tensors."""
    return tuple(torch.from_numpy(a) for a in window_inputs(*args, **kw))


def train_dt(data: StepData, latents: np.ndarray, norm: Normalization, tr: np.ndarray, va: np.ndarray,
             cfg: TrainConfig, ckpt: Path, progress: bool, mats: np.ndarray,
             init: DecisionTransformer | None = None, fields: np.ndarray | None = None,
             res_m: float = 0.1) -> tuple[DecisionTransformer, list[dict]]:
    """Phase 2: action MSE over the real (unpadded) steps of each window that carry an expert label; from
    ``init``'s weights if given (:func:`init_dt_from`). With ``fields`` (the steps' distance fields) the clearance
    loss is added over every real step (``dt_train.clearance_weight``)."""
    torch.manual_seed(cfg.seed)
    model = DecisionTransformer(cfg.dt, cfg.ae.latent_dim)
    if init is not None:
        init_dt_from(model, init)
    tc = cfg.dt_train
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / max(tc.warmup_steps, 1)))
    state = _load(ckpt)
    step, history = 0, []
    if state:
        model.load_state_dict(state["model"]), opt.load_state_dict(state["opt"]), sched.load_state_dict(state["sched"])
        step, history = state["step"], state["history"]
    k = cfg.dt.context_len
    clear = None if fields is None else Clearance(norm, res_m, tc.clearance_margin_m, data, fields, mats)
    bar = tqdm(total=tc.steps, initial=step, desc="phase 2: decision transformer", disable=not progress,
               file=sys.stderr)
    model.train()
    while step < tc.steps:
        rng = np.random.default_rng([cfg.seed, 2, step])
        ends = rng.choice(tr, tc.batch)
        variant = rng.integers(0, len(mats), tc.batch)
        rtg, lat, tgt, shown, mask, act, w = _dt_batch(data, latents, norm, ends, k, variant, mats)
        out = model(rtg, lat, tgt, shown, mask)
        loss = dt_loss(out, act, w)
        if clear is not None:
            loss = loss + tc.clearance_weight * clear.loss(out, ends, variant, mask)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
        opt.step()
        sched.step()
        step += 1
        if step % tc.val_every == 0 or step == tc.steps:
            history.append({"step": step, "train": loss.item(), "lr": sched.get_last_lr()[0],
                            **_dt_val(model, data, latents, norm, va, k, clear)})
            bar.set_postfix(loss=f"{loss.item():.4f}", val=f"{history[-1].get('val', float('nan')):.4f}")
            model.train()
        if step % cfg.checkpoint_every == 0 or step == tc.steps:
            _save(ckpt, {"model": model.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                         "step": step, "history": history})
        bar.update()
    bar.close()
    model.eval()
    return model, history


@torch.no_grad()
def _dt_val(model: DecisionTransformer, data: StepData, latents: np.ndarray, norm: Normalization,
            va: np.ndarray, k: int, clear: Clearance | None = None) -> dict:
    if len(va) == 0:
        return {}
    model.eval()
    va = va[data.labelled(va)]
    if len(va) == 0:
        return {}
    ends = va[np.linspace(0, len(va) - 1, min(512, len(va))).astype(int)]
    rtg, lat, tgt, shown, mask, act, w = _dt_batch(data, latents, norm, ends, k)
    pred = model(rtg, lat, tgt, shown, mask)
    out = {"val": float(dt_loss(pred, act, w)), "val_last": float(((pred[:, -1] - act[:, -1]) ** 2).mean())}
    if clear is not None:
        out.update(clear.report(pred, act, ends, mask))
    return out


def plot_losses(history: list[dict], title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    steps = [h["step"] for h in history]
    ax.plot(steps, [h["train"] for h in history], label="train (batch)")
    if any("val" in h for h in history):
        ax.plot([h["step"] for h in history if "val" in h], [h["val"] for h in history if "val" in h],
                label="validation (unseen worlds)")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def set_cpu_mode(cfg: TrainConfig) -> None:
    """Threads and denormal handling for training. The flush mode is set first: torch's worker threads inherit
    the floating-point mode of the thread that starts them, so it reaches them only if set before they start."""
    torch.set_flush_denormal(cfg.flush_denormal)
    torch.set_num_threads(cfg.threads)


def _source_model(init_from: Path, cfg: TrainConfig) -> tuple[MapEncoder, DecisionTransformer, Normalization,
                                                                  ModelCard]:
    """The model to start from (``--init-from``): its frozen encoder, its DT, its normalization and its card,
    checked against this run's config."""
    from core.config import to_dict
    from learning.export import load_torch_model
    from planner.dt.card import load_card
    from planner.dt.policy import normalization_from_card

    card = load_card(init_from, check_graphs=False)
    enc, dt = load_torch_model(init_from)
    want_n = cfg.n_step if cfg.n_step is not None else "episode"
    if card["n_step"] != want_n:
        raise ValueError(f"--init-from {init_from}: trained with n_step {card['n_step']}, this config has {want_n}")
    src_ae = card.data.get("train_config", {}).get("ae")
    if src_ae != to_dict(cfg.ae):
        raise ValueError(f"--init-from {init_from}: its autoencoder config {src_ae} differs from this config's "
                         f"{to_dict(cfg.ae)}")
    norm = normalization_from_card(card)  # the runtime's reading of the card, so both agree
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc, dt, norm, card


def train(data_dir: Path | list[Path], out: Path, cfg: TrainConfig, progress: bool = True,
          init_from: Path | None = None, latent_cache: Path | None = None) -> dict[str, Any]:
    """Both phases, then ONNX export and the model card; returns the training summary. With ``init_from`` (a
    model directory) phase 1 is skipped: its encoder is reused, its normalization kept, the DT starts from its
    weights (fine-tuning; more modes start as copies of its head). A list of ``data_dir`` trains as one.
    ``latent_cache``: a folder that keeps the frozen encoder's latents between runs (learning/latents.py)."""
    from learning.export import export_model

    set_cpu_mode(cfg)
    t0 = time.perf_counter()
    ckpt = out / "checkpoints"
    ckpt.mkdir(parents=True, exist_ok=True)
    data = load_many(data_dir, cfg.n_step, progress_per_m=cfg.reward_progress_per_m, on_policy=cfg.on_policy)
    tr, va = split_by_world(data, cfg.val_fraction, cfg.seed)
    if len(tr) == 0:
        raise ValueError(f"{data_dir}: no training steps left after the validation split")
    mats = symmetries() if cfg.augment else symmetries()[:1]
    res_m = map_res_m(data_dir)
    source, init = None, None
    if init_from is not None:
        enc, init, norm, source = _source_model(Path(init_from), cfg)
        ae_hist = []
    else:
        enc, ae_hist = train_autoencoder(data, tr, va, cfg, ckpt / "ae.pt", progress, mats, res_m)
    t1 = time.perf_counter()
    latents, latent_counts = encode_cached(enc, data, mats, latent_cache, progress)
    same_reward = source is not None and source.data.get("reward_progress_per_m", 0.0) == cfg.reward_progress_per_m
    if source is None:
        norm = fit_normalization(data, tr, cfg.rtg_scale, cfg.action_length_m, mats)
    elif not same_reward:  # another reward: its RTG is in other units
        norm = dataclasses.replace(norm, rtg_norm=fit_rtg_norm(data, tr[data.labelled(tr)], cfg.rtg_scale))
    fields = distance_fields(data, res_m, progress=progress) if cfg.dt_train.clearance_weight > 0 else None
    model, dt_hist = train_dt(data, latents, norm, tr, va, cfg, ckpt / "dt.pt", progress, mats, init, fields, res_m)
    t2 = time.perf_counter()
    if ae_hist:
        plot_losses(ae_hist, "phase 1: autoencoder (weighted BCE)", out / "loss_autoencoder.png")
    elif (Path(init_from) / "loss_autoencoder.png").exists():  # the encoder's own curve
        shutil.copy(Path(init_from) / "loss_autoencoder.png", out / "loss_autoencoder.png")
    plot_losses(dt_hist, "phase 2: decision transformer (action MSE)", out / "loss_dt.png")
    rtg_user = data.rtg_raw[tr] / cfg.rtg_scale
    summary = {"map_res_m": res_m,
               "trajectories": len(data.expert), "steps": data.n_steps, "train_steps": len(tr), "val_steps": len(va),
               "worlds": len(set(data.world_key)), "ae_wall_s": round(t1 - t0, 1), "dt_wall_s": round(t2 - t1, 1),
               "latents": latent_counts,
               "ae_final": ae_hist[-1] if ae_hist else None, "dt_final": dt_hist[-1] if dt_hist else None,
               "rtg_percentiles": {p: round(float(np.percentile(rtg_user, p)), 3) for p in (1, 5, 25, 50, 75, 95, 99)}}
    if source is not None:
        summary["init_from"] = {"model": str(init_from), "data_digest": source["data_digest"],
                                "onnx_sha256": source["onnx_sha256"], "rtg_range": source["rtg_range"],
                                "rtg_knob": dataclasses.asdict(source.rtg_knob), "same_reward": same_reward}
    card = export_model(enc, model, norm, data, tr, latents[0], cfg, out, summary)
    summary["train_wall_s"] = round(time.perf_counter() - t0, 1)
    (out / "train_log.json").write_text(json.dumps({"summary": summary, "ae": ae_hist, "dt": dt_hist}, indent=1))
    return {**summary, "card": card}
