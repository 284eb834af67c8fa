"""`flightstack collect`, `train` and `probe`: the learned planner's data, training and latent-probe commands."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

from core.config import CONFIG_DIR, load
from flightstack.usage import UsageError, check_out_dir, command_line


def add_parsers(sub: argparse._SubParsersAction) -> None:
    co = sub.add_parser("collect", help="fly the experts and record DT training data")
    co.add_argument("--suite", default="grid,random", help="comma-separated: grid, random")
    co.add_argument("--trajectories", type=int, required=True, metavar="N", help="expert flights to record in all")
    co.add_argument("--out", required=True, metavar="DIR", help="data directory (re-running the same command resumes)")
    co.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                    help="worker processes (default: all cores)")
    co.add_argument("--sensing", default="camera", choices=("camera", "oracle"),
                    help="camera (default: what the drone will see) or oracle")
    co.add_argument("--seed", type=int, default=0, metavar="S",
                    help="world w has seed S + w (training range: 0-799999; default: 0)")
    co.add_argument("--ray", default=None, metavar="ADDRESS",
                    help="spread work over a Ray cluster ('local' starts one)")
    co.add_argument("--config", default=None, metavar="YAML", help="collect YAML (default: config/collect.yaml)")
    co.add_argument("--sim-config", default=None, metavar="YAML", help="sim YAML (default: config/sim.yaml)")
    co.add_argument("--planners-config", default=None, metavar="YAML",
                    help="planners YAML (default: config/planners.yaml): the experts' settings and, with "
                         "--on-policy, the DT's runtime; recorded in the manifest")
    co.add_argument("--on-policy", default=None, metavar="MODEL_DIR",
                    help="fly this DT model instead and label each of its steps with the expert's branch "
                         "(DAgger, docs/decisions.md D43)")
    co.add_argument("--on-policy-rtg", default=None, metavar="LO,HI",
                    help="with --on-policy: the DT's RTG, drawn per trajectory within [LO, HI] (default: the "
                         "model card's knob, safe end to efficient end)")
    co.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    tr = sub.add_parser("train", help="train the autoencoder and the DT, export ONNX and the model card")
    tr.add_argument("--data", required=True, action="append", metavar="DIR",
                    help="data directory; repeat to train on several as one (e.g. expert and on-policy data)")
    tr.add_argument("--out", required=True, metavar="DIR", help="model directory, e.g. models/NAME")
    tr.add_argument("--config", default=None, metavar="YAML", help="training YAML (default: config/train.yaml)")
    tr.add_argument("--n-step", default=None, help="override the config's N-step RTG: N, or 'episode' (ablation)")
    tr.add_argument("--init-from", default=None, metavar="MODEL_DIR",
                    help="fine-tune: reuse this model's encoder and normalization, start the DT from its weights")
    tr.add_argument("--latent-cache", default=None, metavar="DIR",
                    help="keep the frozen encoder's map latents here and reuse them in later runs (fine-tunes on "
                         "the same data skip most of their encoding; ~4 KB per distinct map)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    pr = sub.add_parser("probe", help="does a model's map latent say where the obstacles are? (ridge and MLP "
                                      "probes, JSON)")
    pr.add_argument("--model", required=True, metavar="DIR", help="model directory (its torch_weights.pt)")
    pr.add_argument("--data", required=True, action="append", metavar="DIR", help="data directory; repeatable")
    pr.add_argument("--steps", type=int, default=20000, help="steps sampled, a fifth of them from unseen worlds")
    pr.add_argument("--seed", type=int, default=0, help="which worlds are unseen, which steps are sampled")
    pr.add_argument("--out", default=None, metavar="FILE", help="also write the report here")


HELD_OUT_SEED_MIN = 900_000
"""World seeds from here on are held out: never collected, never used for tuning (see docs/results.md)."""


def cmd_collect(args: argparse.Namespace) -> int:
    from learning.collect import CollectConfig
    from learning.collection import CollectError, collect
    from learning.planners import EXPERT_NAMES, SENSING_NAMES, load_planners_config
    from learning.settings import load_sim_config
    from sim.worlds import SUITES

    suites = [s.strip() for s in args.suite.split(",") if s.strip()]
    bad = [s for s in suites if s not in SUITES]
    if not suites or bad:
        raise UsageError(f"--suite: unknown suite {bad[0] if bad else ''!r} (choose from grid, random)")
    if args.trajectories < 1:
        raise UsageError(f"--trajectories: must be at least 1, got {args.trajectories}")
    if args.workers < 1:
        raise UsageError(f"--workers: must be at least 1, got {args.workers}")
    if args.sensing not in SENSING_NAMES:
        raise UsageError(f"--sensing: unknown sensing {args.sensing!r} (choose from {', '.join(SENSING_NAMES)})")
    cfg = load(CollectConfig, args.config or CONFIG_DIR / "collect.yaml")
    unknown = [e for e in cfg.experts if e not in EXPERT_NAMES]
    if unknown:
        raise UsageError(f"collect config: unknown expert {unknown[0]!r} (choose from {', '.join(EXPERT_NAMES)})")
    last_world = args.seed + (args.trajectories - 1) // cfg.per_world
    if last_world >= HELD_OUT_SEED_MIN:
        raise UsageError(f"--seed: worlds {args.seed}..{last_world} reach the held-out range "
                              f"(>= {HELD_OUT_SEED_MIN}); collect from a lower seed")
    sim = load_sim_config(args.sim_config)
    planners = load_planners_config(args.planners_config)
    # A branch flies the action's whole horizon (2 s = 4 plan periods at 2 Hz).
    on_policy = _on_policy(args, max(1, round(cfg.horizon_s * sim.episode.plan_rate_hz)))
    t0 = time.perf_counter()
    try:
        manifest = collect(args.trajectories, suites, Path(args.out), args.seed, args.sensing, args.workers, cfg,
                           sim, planners, ray_address=args.ray,
                           progress=not args.no_progress, on_policy=on_policy)
    except CollectError as exc:
        raise UsageError(str(exc)) from None
    summary = {k: manifest[k] for k in ("trajectories", "steps", "bytes_per_step", "digest")}
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    summary["per_expert"] = {e: {k: v for k, v in s.items() if k in ("trajectories", "steps", "successes",
                                                                        "collisions")}
                             for e, s in manifest["per_expert"].items()}
    print(json.dumps(summary, indent=2))
    return 0


def _on_policy(args: argparse.Namespace, branch_steps: int) -> dict | None:
    """``--on-policy``'s settings for the collection (the model named by its ONNX hashes, so that resuming
    with another model is refused)."""
    if args.on_policy is None:
        return None
    from planner.dt.card import CardError, load_card

    try:
        card = load_card(Path(args.on_policy))
    except (CardError, FileNotFoundError) as exc:
        raise UsageError(f"--on-policy {args.on_policy}: {exc}") from None
    if args.on_policy_rtg is None:
        lo, hi = card.rtg_knob.safe, card.rtg_knob.efficient
    else:
        try:
            lo, hi = (float(v) for v in args.on_policy_rtg.split(","))
        except ValueError:
            raise UsageError(f"--on-policy-rtg: expected LO,HI, got {args.on_policy_rtg!r}") from None
    if not lo <= hi:
        raise UsageError(f"--on-policy-rtg: LO must not exceed HI, got {lo},{hi}")
    return {"model": str(Path(args.on_policy)), "onnx_sha256": card["onnx_sha256"], "rtg": [lo, hi],
            "branch_steps": branch_steps}


def cmd_probe(args: argparse.Namespace) -> int:
    from learning.probe import probe
    from learning.train_data import load_many, map_res_m

    data = [Path(d) for d in args.data]
    for d in data:
        if not (d / "manifest.json").exists():
            raise UsageError(f"--data {d}: no manifest.json (make one with `flightstack collect`)")
    if not (Path(args.model) / "torch_weights.pt").exists():
        raise UsageError(f"--model {args.model}: no torch_weights.pt (a model directory made by `flightstack train`)")
    if args.steps < 10:
        raise UsageError(f"--steps: at least 10, got {args.steps}")
    report = probe(Path(args.model), load_many(data, None), map_res_m(data), args.steps, seed=args.seed)
    report["command"] = command_line(args)
    text = json.dumps(report, indent=2)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from learning.train import TrainConfig, train

    data = [Path(d) for d in args.data]
    for d in data:
        if not (d / "manifest.json").exists():
            raise UsageError(f"--data {d}: no manifest.json (make one with `flightstack collect`)")
    cfg = load(TrainConfig, args.config or CONFIG_DIR / "train.yaml")
    if args.n_step is not None:
        if args.n_step == "episode":
            cfg = dataclasses.replace(cfg, n_step=None)
        elif args.n_step.isdigit() and int(args.n_step) >= 1:
            cfg = dataclasses.replace(cfg, n_step=int(args.n_step))
        else:
            raise UsageError(f"--n-step: expected a positive integer or 'episode', got {args.n_step!r}")
    init_from = None
    if args.init_from is not None:
        init_from = Path(args.init_from)
        if not (init_from / "torch_weights.pt").exists():
            raise UsageError(f"--init-from {init_from}: no torch_weights.pt (a model directory made by "
                                  "`flightstack train`)")
    cache = None if args.latent_cache is None else Path(args.latent_cache)
    if cache is not None:  # checked now, not after the encoding it would store
        check_out_dir(cache, "--latent-cache")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        result = train(data, out, cfg, progress=not args.no_progress, init_from=init_from, latent_cache=cache)
    except ValueError as exc:
        if init_from is None:
            raise
        raise UsageError(str(exc)) from None
    card = result.pop("card")
    print(json.dumps({"model": str(out), "train_wall_s": result["train_wall_s"], "rtg_range": card["rtg_range"],
                      "rtg_knob": card["rtg_knob"], "parity": card["parity"],
                      "latents": result["latents"], "ae_final": result["ae_final"], "dt_final": result["dt_final"]},
                     indent=2))
    return 0
