"""Training data in memory: steps of all trajectories, the split by world, normalization, context windows.

NumPy only; the torch training loop (``learning/train.py``) draws its batches from here.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from learning.dataset import decode, load_manifest
from learning.onpolicy_data import OnPolicyTrainConfig, branch_rtg
from learning.reward import n_step_rtg, progress_m
from planner import quintic
from planner.dt.normalization import Normalization, symmetries, transform_actions, transform_xy


@dataclass(eq=False)
class StepData:
    """All steps of a dataset, trajectory after trajectory."""

    maps_bits: np.ndarray
    """(S, B) bit-packed o_map."""
    target: np.ndarray
    """(S, 12) raw o_target."""
    action: np.ndarray
    """(S, 9) raw a3..a5."""
    reward: np.ndarray
    """(S,) the reward the RTG sums: the cell count of the window the step's action leads to, progress added
    (D16, D38)."""
    rtg_raw: np.ndarray
    """(S,) N-step return in reward cells."""
    traj_start: np.ndarray
    """(S,) index of the first step of each step's trajectory."""
    traj_of_step: np.ndarray
    world_key: list[str]
    """Per trajectory: 'suite-seed'."""
    expert: list[str]
    obs_shape: tuple[int, int, int]
    digest: str
    horizon_s: float
    label_ok: np.ndarray | None = None
    """(S,) bool: the step's action label is the expert's (False around injected detours, D22); None = all."""
    on_policy: np.ndarray | None = None
    """(S,) bool: the step is from an on-policy record (the DT flew, an expert branch labels it); None = none."""
    style: list[float | None] | None = None
    """Per trajectory: the expert flight's drawn style (0: its closest margin, 1: its widest; ``meta["style"]``),
    None for on-policy records and flights without one; None = no styles known."""

    def labelled(self, idx: np.ndarray) -> np.ndarray:
        """Whether each step of ``idx`` (any shape) carries an expert action label."""
        if self.label_ok is None:
            return np.ones(np.shape(idx), bool)
        return self.label_ok[idx]

    @property
    def n_steps(self) -> int:
        return len(self.reward)

    def maps(self, idx: np.ndarray) -> np.ndarray:
        """Unpacked maps (len(idx), *obs_shape) float32."""
        n = int(np.prod(self.obs_shape))
        bits = np.unpackbits(self.maps_bits[idx], axis=1, count=n)
        return bits.reshape(len(idx), *self.obs_shape).astype(np.float32)


def step_rewards(reward: np.ndarray) -> np.ndarray:
    """Per-step rewards for the RTG: step t's reward is the count in the window its action leads to, r(s_t, a_t)
    read at t + 1 (the last step keeps its own). Its own window's count is a function of the state the DT already
    sees and tells it nothing about which action to take (D16)."""
    return np.concatenate([reward[1:], reward[-1:]])


def trajectory_rewards(rec, progress_per_m: float = 0.0) -> np.ndarray:
    """(T,) what each step of a record (``learning.dataset.TrajectoryRecord``) earns towards its RTG: its cell
    count (:func:`step_rewards`), plus ``progress_per_m`` per metre it brings the drone nearer the goal (D38)."""
    rewards = step_rewards(rec.reward).astype(float)
    if progress_per_m:
        rewards = rewards + progress_per_m * progress_m(rec.pos_ned_m, rec.meta["goal_ned_m"])
    return rewards


def label_mask(stamp_s: np.ndarray, perturbed: np.ndarray | None, action: np.ndarray, horizon_s: float) -> np.ndarray:
    """(T,) which steps carry an expert label: a finite ``action`` none of whose plans flown over the step's
    horizon was an injected detour (the fit to the executed reference would learn the detour)."""
    ok = np.all(np.isfinite(action), axis=1)
    if perturbed is None:
        return ok
    stamps = np.asarray(stamp_s, dtype=float)
    hit = stamps[np.asarray(perturbed, bool)]
    if len(hit) == 0:
        return ok
    after = np.searchsorted(hit, stamps - 1e-6)  # first detour at or after each step
    nxt = np.where(after < len(hit), hit[np.minimum(after, len(hit) - 1)], np.inf)
    return ok & (nxt > stamps + horizon_s + 1e-6)


def load_steps(root: Path, n_step: int | None, progress_per_m: float = 0.0,
               on_policy: OnPolicyTrainConfig | None = None) -> StepData:
    """Read the trajectories listed in ``root/manifest.json``: the expert flights that reached the goal (one that
    timed out or collided is not expert behaviour) and the on-policy records (``learning/onpolicy.py``) whose DT
    flight's outcome is in ``on_policy.outcomes``, each whole. ``n_step`` None = whole-episode RTG;
    ``progress_per_m`` adds that many reward cells per metre each step brings the drone nearer the goal
    (:func:`learning.reward.progress_m`, D38)."""
    on_policy = on_policy or OnPolicyTrainConfig()
    manifest = load_manifest(root)
    files = [e for e in manifest["files"]
             if e["outcome"] in (on_policy.outcomes if e.get("on_policy") else ("goal",))]
    if not files:
        raise ValueError(f"{root}: the manifest lists no trajectories to train on (expert flights that reached the "
                         f"goal, on-policy records with outcome in {list(on_policy.outcomes)})")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("bits", "target", "action", "reward", "rtg", "start", "traj",
                                                          "ok", "onp")}
    keys, experts, styles = [], [], []
    offset = 0
    shape = horizon = None
    for t, entry in enumerate(files):
        rec = decode(root / entry["file"])
        relabelled = rec.branch_cells is not None
        n = rec.steps
        shape = tuple(rec.meta["obs_shape"])
        horizon = float(rec.meta["horizon_s"])
        parts["bits"].append(rec.o_map_bits)
        parts["target"].append(rec.o_target)
        action = np.asarray(rec.action, dtype=np.float32)
        ok = label_mask(rec.stamp_s, rec.perturbed, action, horizon)
        parts["action"].append(np.where(ok[:, None], action, 0.0))
        parts["ok"].append(ok)
        parts["onp"].append(np.full(n, relabelled))
        if relabelled:
            parts["rtg"].append(branch_rtg(rec, n_step, progress_per_m))
            parts["reward"].append(rec.branch_cells[:, 1].astype(float))
        else:
            rewards = trajectory_rewards(rec, progress_per_m)
            parts["reward"].append(rewards)
            parts["rtg"].append(n_step_rtg(rewards, n_step))
        parts["start"].append(np.full(n, offset))
        parts["traj"].append(np.full(n, t))
        keys.append(f"{rec.meta['suite']}-{rec.meta['world_seed']}")
        experts.append(rec.meta["expert"])
        styles.append(None if relabelled else (rec.meta.get("style") or {}).get("style"))
        offset += n
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return StepData(cat["bits"], cat["target"].astype(np.float32), cat["action"].astype(np.float32),
                    cat["reward"].astype(np.float32), cat["rtg"].astype(np.float32), cat["start"], cat["traj"],
                    keys, experts, shape, manifest["digest"], horizon, cat["ok"], cat["onp"], styles)


def load_many(roots: Path | list[Path], *args: Any, **kwargs: Any) -> StepData:
    """:func:`load_steps` over several data directories (e.g. expert flights and on-policy relabellings), one
    after the other; the digest of one directory is its own, of several the SHA-256 over theirs in order."""
    roots = [Path(r) for r in (roots if isinstance(roots, list) else [roots])]
    if len(roots) == 1:
        return load_steps(roots[0], *args, **kwargs)
    parts = [load_steps(r, *args, **kwargs) for r in roots]
    shapes = {p.obs_shape for p in parts}
    horizons = {p.horizon_s for p in parts}
    if len(shapes) > 1 or len(horizons) > 1:
        raise ValueError(f"{', '.join(map(str, roots))}: the directories differ in window shape or action horizon "
                         f"({sorted(shapes)}, {sorted(horizons)})")
    steps = np.cumsum([0] + [p.n_steps for p in parts[:-1]])
    trajs = np.cumsum([0] + [len(p.expert) for p in parts[:-1]])
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    return StepData(cat("maps_bits"), cat("target"), cat("action"), cat("reward"), cat("rtg_raw"),
                    np.concatenate([p.traj_start + o for p, o in zip(parts, steps)]),
                    np.concatenate([p.traj_of_step + o for p, o in zip(parts, trajs)]),
                    [k for p in parts for k in p.world_key], [e for p in parts for e in p.expert], parts[0].obs_shape,
                    hashlib.sha256("".join(p.digest for p in parts).encode()).hexdigest(), parts[0].horizon_s,
                    np.concatenate([p.labelled(np.arange(p.n_steps)) for p in parts]),
                    np.concatenate([np.zeros(p.n_steps, bool) if p.on_policy is None else p.on_policy for p in parts]),
                    [s for p in parts for s in (p.style or [None] * len(p.expert))])


def map_res_m(roots: Path | list[Path]) -> float:
    """The window resolution (m) the data directories were collected at (they must agree)."""
    roots = roots if isinstance(roots, list) else [roots]
    res = {float(load_manifest(r)["settings"]["sim"]["observation"]["res_m"]) for r in roots}
    if len(res) > 1:
        raise ValueError(f"{', '.join(map(str, roots))}: the map resolutions differ ({sorted(res)})")
    return res.pop()


def split_by_world(data: StepData, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Step indices (train, val): whole worlds go to validation, chosen by a seeded hash of their key, so that
    validation measures generalization to unseen worlds. At least one world is held out when there are two."""
    worlds = sorted(set(data.world_key))
    score = {w: int(hashlib.sha256(f"{seed}:{w}".encode()).hexdigest()[:8], 16) / 0xFFFFFFFF for w in worlds}
    val_worlds = {w for w in worlds if score[w] < val_fraction}
    if not val_worlds and len(worlds) > 1 and val_fraction > 0:
        val_worlds = {min(worlds, key=score.get)}
    if len(val_worlds) == len(worlds):
        val_worlds.discard(max(worlds, key=score.get))
    in_val = np.array([data.world_key[t] in val_worlds for t in data.traj_of_step])
    return np.nonzero(~in_val)[0], np.nonzero(in_val)[0]


def fit_normalization(data: StepData, idx: np.ndarray, rtg_scale: float, action_length_m: float,
                      mats: np.ndarray | None = None) -> Normalization:
    """Statistics of the training steps — under every symmetry in ``mats`` when augmenting, so that x and y share
    one scale and the normalization itself stays symmetric."""
    idx = idx[data.labelled(idx)]
    sub = idx[np.linspace(0, len(idx) - 1, min(len(idx), 40_000)).astype(int)]
    if mats is None:
        mats = symmetries()[:1]
    target = np.concatenate([transform_xy(data.target[sub], np.repeat(m[None], len(sub), 0)) for m in mats])
    actions = np.concatenate([transform_actions(data.action[sub], np.repeat(m[None], len(sub), 0)) for m in mats])
    std = np.maximum(target.std(axis=0), 1e-3)
    scale = np.tile(quintic.tail_scale(data.horizon_s, action_length_m), 3)
    a = np.abs(actions * scale)
    # 99.5th percentile maps to 0.8: tanh can still reach the rare larger actions, which are clipped at 0.999.
    action_scale = np.maximum(np.percentile(a, 99.5, axis=0) / 0.8, 1e-3)
    return Normalization(target.mean(axis=0), std, action_length_m, action_scale, data.horizon_s, rtg_scale,
                         fit_rtg_norm(data, idx, rtg_scale))


def fit_rtg_norm(data: StepData, idx: np.ndarray, rtg_scale: float) -> float:
    """The network's RTG divisor: the 95th percentile of the training steps' RTG in user units."""
    return max(float(np.percentile(data.rtg_raw[idx] / rtg_scale, 95)), 1e-3)


def window_inputs(data: StepData, latents: np.ndarray, norm: Normalization, ends: np.ndarray, k: int,
                  variant: np.ndarray | None = None, mats: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """DT inputs (rtg, latent, target, context actions, mask), the target actions and the loss weight (B, K)
    (the mask where the step carries an expert label) for the windows ending at ``ends``, as the runtime feeds
    them; window b seen under symmetry ``mats[variant[b]]`` (``latents`` (n_sym, S, L) holds every copy's
    latents). The action tokens the DT is shown carry zeros: shown its past actions, it copies them and ignores
    the map and the RTG (D15); the card's ``context_actions: false`` tells the runtime."""
    idx, mask = windows(data, ends, k)
    variant = np.zeros(len(ends), int) if variant is None else variant
    mats = symmetries()[:1] if mats is None else mats
    m = np.repeat(mats[variant][:, None], k, axis=1)  # (B, K, 2, 2)
    rtg = norm.rtg_in(data.rtg_raw[idx] / norm.rtg_scale)[..., None]
    act = norm.action_in(transform_actions(data.action[idx], m))
    target = norm.target_in(transform_xy(data.target[idx], m))
    weight = mask * data.labelled(idx).astype(np.float32)
    return rtg, latents[variant[:, None], idx], target, np.zeros_like(act), mask, act, weight


def windows(data: StepData, ends: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Step indices (B, K) of the context windows ending at ``ends``, left-padded within each trajectory, and
    the mask (B, K): 1 for real steps, 0 for padding (whose index repeats the trajectory's first step)."""
    idx = ends[:, None] - (k - 1) + np.arange(k)[None, :]
    start = data.traj_start[ends][:, None]
    mask = (idx >= start).astype(np.float32)
    return np.maximum(idx, start), mask
