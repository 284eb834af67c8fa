"""ONNX export of the encoder and the DT, the model card, and the torch ↔ onnxruntime parity check."""

from __future__ import annotations

import datetime
import json
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from learning.dt_model import DecisionTransformer, MapEncoder
from learning.reward import rtg_units
from learning.train_data import StepData, window_inputs
from planner.dt.card import CARD_FILE, CARD_FORMAT, HYPOTHESES_REJECTED, sha256_of
from planner.dt.normalization import Normalization

DT_INPUTS = ("rtg", "latent", "target", "action", "mask")
TORCH_WEIGHTS = "torch_weights.pt"


def _export(module: torch.nn.Module, args: tuple, path: Path, inputs: list[str], outputs: list[str]) -> None:
    logging.getLogger("torch.onnx").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, args, str(path), input_names=inputs, output_names=outputs, dynamo=True,
                          verbose=False, external_data=False)


def dt_example(data: StepData, latents: np.ndarray, norm: Normalization, end: int, k: int) -> tuple[np.ndarray, ...]:
    """DT inputs (batch 1) of the window ending at step ``end`` of the dataset, as the runtime feeds them."""
    return window_inputs(data, latents[None], norm, np.array([end]), k)[:5]


KNOB_EFFICIENT_PERCENTILE = 95.0
"""The knob's efficient end: this percentile of the training steps' RTG."""
KNOB_WIDEST_SHARE = 0.2
"""The knob's safe end: the median RTG of the steps of this share of the styled expert flights, those flown with
the widest margins."""


def rtg_knob(data: StepData, tr: np.ndarray, rtg_scale: float) -> dict[str, float]:
    """The card's ``rtg_knob`` from the training steps ``tr``, in user units (RTG / ``rtg_scale``).

    - default: their median RTG;
    - efficient end: their ``KNOB_EFFICIENT_PERCENTILE`` (95th) percentile, the fastest flying the data hold
      often enough to learn;
    - safe end: what the experts earned flying their widest styles, the median RTG over the steps of the
      ``KNOB_WIDEST_SHARE`` (a fifth) of the styled training flights with the highest style (at least one).

    The ends are rounded to 0.1, as an RTG is asked for. The shipped model's knob comes from this procedure
    over all its goal flights (D38, D40); over the training split alone the safe end may differ by a little.
    Where it gives no safe end below the efficient one (no styled flights, or too few), the safe end is the 5th
    percentile."""
    rtg = data.rtg_raw / rtg_scale
    default = round(float(np.median(rtg[tr])), 4)
    efficient = round(float(np.percentile(rtg[tr], KNOB_EFFICIENT_PERCENTILE)), 1)
    styles = data.style or [None] * len(data.expert)
    trajs = np.unique(data.traj_of_step[tr])
    styled = sorted((t for t in trajs if styles[t] is not None), key=lambda t: styles[t])
    safe = None
    if styled:
        widest = styled[-max(int(len(styled) * KNOB_WIDEST_SHARE + 1e-9), 1):]
        steps = tr[np.isin(data.traj_of_step[tr], widest)]
        safe = round(float(np.median(rtg[steps])), 1)
    if safe is None or not safe < efficient:
        safe = round(float(np.percentile(rtg[tr], 5.0)), 1)
    if not safe < efficient:  # data with (nearly) one RTG: a knob of width 0.1 about it
        safe, efficient = round(default - 0.05, 4), round(default + 0.05, 4)
    return {"safe": safe, "efficient": efficient, "default": default}


def parity(enc: MapEncoder, model: DecisionTransformer, enc_path: Path, dt_path: Path,
           samples: list[tuple[np.ndarray, tuple[np.ndarray, ...]]]) -> dict[str, float]:
    """Max |torch − onnxruntime| over (o_map, dt inputs) samples, for each graph."""
    import onnxruntime as ort

    s_enc = ort.InferenceSession(str(enc_path), providers=["CPUExecutionProvider"])
    s_dt = ort.InferenceSession(str(dt_path), providers=["CPUExecutionProvider"])
    err_enc = err_dt = 0.0
    with torch.no_grad():
        for o_map, dt_in in samples:
            ref = enc(torch.from_numpy(o_map)).numpy()
            err_enc = max(err_enc, float(np.abs(s_enc.run(None, {"o_map": o_map})[0] - ref).max()))
            ref = model(*(torch.from_numpy(a) for a in dt_in)).numpy()
            got = s_dt.run(None, dict(zip(DT_INPUTS, dt_in)))[0]
            err_dt = max(err_dt, float(np.abs(got - ref).max()))
    return {"encoder_max_abs_err": err_enc, "dt_max_abs_err": err_dt}


def random_samples(obs_shape: tuple, k: int, latent_dim: int, n: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        o_map = (rng.random((1, *obs_shape)) < 0.05).astype(np.float32)
        mask = np.ones((1, k), np.float32)
        mask[0, : rng.integers(0, k)] = 0.0
        dt_in = (rng.normal(size=(1, k, 1)).astype(np.float32), rng.normal(size=(1, k, latent_dim)).astype(np.float32),
                 rng.normal(size=(1, k, 12)).astype(np.float32),
                 rng.uniform(-1, 1, size=(1, k, 9)).astype(np.float32), mask)
        out.append((o_map, dt_in))
    return out


def export_model(enc: MapEncoder, model: DecisionTransformer, norm: Normalization, data: StepData, tr: np.ndarray,
                 latents: np.ndarray, cfg: Any, out: Path, training: dict[str, Any]) -> dict[str, Any]:
    """Write encoder.onnx, dt.onnx and card.json into ``out``; verify parity on random and dataset inputs."""
    from core.config import to_dict

    k = cfg.dt.context_len
    enc.eval()
    model.eval()
    enc_path, dt_path = out / "encoder.onnx", out / "dt.onnx"
    example_map = data.maps(np.array([tr[0]]))
    _export(enc, (torch.from_numpy(example_map),), enc_path, ["o_map"], ["latent"])
    example = tuple(torch.from_numpy(a) for a in dt_example(data, latents, norm, int(tr[0]), k))
    _export(model, example, dt_path, list(DT_INPUTS), ["action_pred"])
    rng = np.random.default_rng(cfg.seed)
    picks = rng.choice(data.n_steps, size=min(16, data.n_steps), replace=False)
    samples = [(data.maps(np.array([i])), dt_example(data, latents, norm, int(i), k)) for i in picks]
    checks = {"random": parity(enc, model, enc_path, dt_path,
                               random_samples(data.obs_shape, k, cfg.ae.latent_dim, 8, cfg.seed)),
              "dataset": parity(enc, model, enc_path, dt_path, samples)}
    rtg_user = data.rtg_raw[tr] / norm.rtg_scale
    rtg_range = [round(float(rtg_user.min()), 4), round(float(rtg_user.max()), 4)]
    knob = rtg_knob(data, tr, norm.rtg_scale)
    source = training.get("init_from")
    if source and source["same_reward"]:  # fine-tuned on the same reward: it has seen its source's data too, and
        # its RTG knob stays the source's
        rtg_range = [min(rtg_range[0], source["rtg_range"][0]), max(rtg_range[1], source["rtg_range"][1])]
        knob = dict(source["rtg_knob"])
    card = {
        "format": CARD_FORMAT,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "files": {"encoder": enc_path.name, "dt": dt_path.name},
        "onnx_sha256": {"encoder": sha256_of(enc_path), "dt": sha256_of(dt_path)},
        "obs_shape": list(data.obs_shape), "map_res_m": float(training.get("map_res_m", 0.1)),
        "latent_dim": cfg.ae.latent_dim, "context_len": k, "target_dim": cfg.dt.target_dim,
        "action_dim": cfg.dt.action_dim,
        "action_norm": {"horizon_s": norm.horizon_s, "length_m": norm.action_length_m,
                        "scale": norm.action_scale.tolist(), "layout": "a3,a4,a5 for x, then y, then z"},
        "target_norm": {"mean": norm.target_mean.tolist(), "std": norm.target_std.tolist()},
        "rtg_scale": norm.rtg_scale, "rtg_norm": norm.rtg_norm,
        "rtg_units": rtg_units(cfg.reward_progress_per_m, norm.rtg_scale),
        "reward_progress_per_m": cfg.reward_progress_per_m,
        "n_step": cfg.n_step if cfg.n_step is not None else "episode", "horizon_s": norm.horizon_s,
        # What the training fixed: the reward counts the window an action leads to (D16), the action tokens carry
        # zeros (D15: the runtime reads this), the label is the fit to the executed reference.
        "reward_timing": "next", "context_actions": False, "action_label": "executed",
        "rtg_range": rtg_range, "rtg_knob": knob,
        "data_digest": data.digest, "parity": checks, "train_config": to_dict(cfg), "training": training,
        "evaluation": None,
    }
    (out / CARD_FILE).write_text(json.dumps(card, indent=1))
    # Weights only (no optimizer state): the torch side of `flightstack bench planner` and of parity checks.
    torch.save({"encoder": enc.state_dict(), "dt": model.state_dict(), "ae": to_dict(cfg.ae),
                "dt_config": to_dict(cfg.dt), "obs_shape": list(data.obs_shape)}, out / TORCH_WEIGHTS)
    return card


def load_torch_model(model_dir: Path) -> tuple[MapEncoder, DecisionTransformer]:
    """The torch twins of a model directory's ONNX graphs (eval mode)."""
    from core.config import from_dict
    from learning.dt_model import AEConfig, DTConfig

    w = torch.load(Path(model_dir) / TORCH_WEIGHTS, weights_only=False)
    dt_config = dict(w["dt_config"])
    if int(dt_config.pop("action_modes", 1)) != 1 or dt_config.pop("cost_head", False):
        raise ValueError(f"{model_dir}: a model with several hypotheses ({HYPOTHESES_REJECTED}); this code trains "
                         f"and flies one action per step")
    ae_cfg, dt_cfg = from_dict(AEConfig, w["ae"]), from_dict(DTConfig, dt_config)
    enc = MapEncoder(ae_cfg, tuple(w["obs_shape"]))
    enc.load_state_dict(w["encoder"])
    model = DecisionTransformer(dt_cfg, ae_cfg.latent_dim)
    model.load_state_dict(w["dt"])
    return enc.eval(), model.eval()


def torch_step_ms(model_dir: Path, maps: list[np.ndarray], k: int) -> list[float]:
    """Milliseconds per encoder + DT forward in torch on one thread, one per map (for `bench planner`)."""
    import time

    torch.set_num_threads(1)
    enc, model = load_torch_model(model_dir)
    ms = []
    with torch.no_grad():
        for o_map in maps:
            t0 = time.perf_counter()
            z = enc(torch.from_numpy(o_map.astype(np.float32)[None]))
            model(torch.zeros(1, k, 1), z[:, None].expand(1, k, -1).contiguous(), torch.zeros(1, k, 12),
                  torch.zeros(1, k, 9), torch.ones(1, k))
            ms.append((time.perf_counter() - t0) * 1e3)
    return ms
