"""Diagnostic: how much of the action label is predictable from what the DT sees, on unseen worlds.

Fits a small MLP from (target vector, RTG) and from (map latent, target vector, RTG) to the normalized action and
prints the R² on the training worlds and on the held-out validation worlds (the same split as `flightstack
train`). Used for docs/decisions.md D21:

    .venv/bin/python scripts/probe_actions.py --data DATA --model models/dt-default [--label executed|plan]
        [--expert medial|ego|vigo] [--steps 1500]

Training-side only (imports torch). Figures depend on the data, the model's encoder and the seed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from planner.card import load_card
from planner.export import load_torch_model
from planner.policy import normalization_from_card
from planner.train_data import load_steps, split_by_world


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--model", default=Path("models/dt-default"), type=Path)
    ap.add_argument("--label", default="executed", choices=("executed", "plan"))
    ap.add_argument("--expert", default=None)
    ap.add_argument("--steps", default=1500, type=int)
    ap.add_argument("--max-train", default=150_000, type=int)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    card = load_card(args.model)
    norm = normalization_from_card(card)
    enc, _ = load_torch_model(args.model)
    data = load_steps(args.data, card["n_step"], ("goal",), card.data.get("reward_timing", "next"), args.label)
    tr, va = split_by_world(data, 0.15, 0)
    if args.expert:
        ex = np.array([data.expert[t] for t in data.traj_of_step])
        tr, va = tr[ex[tr] == args.expert], va[ex[va] == args.expert]
    tr = rng.choice(tr, min(args.max_train, len(tr)), replace=False)

    def latents(idx: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return np.concatenate([enc(torch.from_numpy(data.maps(idx[a:a + 512]))).numpy()
                                   for a in range(0, len(idx), 512)])

    lat_tr, lat_va = latents(tr), latents(va)
    mu, sd = lat_tr.mean(0), lat_tr.std(0) + 1e-6
    lat_tr, lat_va = (lat_tr - mu) / sd, (lat_va - mu) / sd

    def base(i: np.ndarray) -> np.ndarray:
        rtg = norm.rtg_in(data.rtg_raw[i] / norm.rtg_scale)[:, None]
        return np.hstack([norm.target_in(data.target[i]), rtg]).astype(np.float32)

    y_tr, y_va = norm.action_in(data.action[tr]), norm.action_in(data.action[va])
    out = {"data": str(args.data), "label": args.label, "expert": args.expert, "train_steps": len(tr),
           "val_steps": len(va)}
    for name, x_tr, x_va in (("target", base(tr), base(va)),
                             ("latent+target", np.hstack([lat_tr, base(tr)]), np.hstack([lat_va, base(va)]))):
        xt, xv, yt = torch.from_numpy(x_tr), torch.from_numpy(x_va), torch.from_numpy(y_tr)
        net = torch.nn.Sequential(torch.nn.Linear(xt.shape[1], 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                                  torch.nn.ReLU(), torch.nn.Linear(256, 9))
        opt = torch.optim.Adam(net.parameters(), 1e-3)
        for _ in range(args.steps):
            b = torch.from_numpy(rng.integers(0, len(xt), 256))
            loss = ((torch.tanh(net(xt[b])) - yt[b]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            p_tr, p_va = torch.tanh(net(xt)).numpy(), torch.tanh(net(xv)).numpy()
        r2 = lambda p, y: float(1 - ((p - y) ** 2).sum() / ((y - y.mean(0)) ** 2).sum())  # noqa: E731
        out[name] = {"train_r2": round(r2(p_tr, y_tr), 3), "val_r2": round(r2(p_va, y_va), 3)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
