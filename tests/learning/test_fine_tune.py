"""`flightstack train --init-from`: a fine-tune starts from its source model (D33); a card with several
hypotheses, which D68 rejected, is refused at load."""

import json
import shutil

import numpy as np
import pytest
import torch

from flightstack.cli import main
from planner.dt.card import CardError, load_card


def test_fine_tuning_starts_from_the_source_model(model, capsys):
    from learning.export import load_torch_model

    root, data, out = model
    cfg = root / "train_ft0.yaml"
    # lr 0: the fine-tune is its starting point, so it must answer exactly as its source does
    cfg.write_text((root / "train.yaml").read_text().replace("val_every: 8}", "val_every: 8, lr: 0.0}"))
    ft = root / "model_ft0"
    assert main(["train", "--data", str(data), "--out", str(ft), "--config", str(cfg), "--init-from", str(out),
                 "--no-progress"]) == 0
    src_enc, src_dt = load_torch_model(out)
    enc, dt = load_torch_model(ft)
    for a, b in zip(src_enc.state_dict().values(), enc.state_dict().values(), strict=True):
        assert torch.equal(a, b)  # phase 1 skipped: the source's encoder as it is
    card, src_card = load_card(ft), load_card(out)
    assert card["training"]["init_from"]["data_digest"] == src_card["data_digest"]
    assert card["target_norm"] == src_card["target_norm"] and card["rtg_norm"] == src_card["rtg_norm"]
    assert card["rtg_knob"] == src_card["rtg_knob"]  # the same reward: the source's knob
    rng = np.random.default_rng(1)
    k = src_card["context_len"]
    x = (torch.from_numpy(rng.normal(size=(2, k, 1)).astype(np.float32)),
         torch.from_numpy(rng.normal(size=(2, k, 16)).astype(np.float32)),
         torch.from_numpy(rng.normal(size=(2, k, 12)).astype(np.float32)), torch.zeros(2, k, 9), torch.ones(2, k))
    with torch.no_grad():
        assert torch.allclose(dt(*x), src_dt(*x), atol=1e-6)
    bad = root / "train_bad.yaml"
    bad.write_text((root / "train.yaml").read_text().replace("latent_dim: 16", "latent_dim: 32"))
    capsys.readouterr()
    assert main(["train", "--data", str(data), "--out", str(root / "model_bad"), "--config", str(bad),
                 "--init-from", str(out), "--no-progress"]) == 2
    assert "autoencoder config" in capsys.readouterr().err


def test_a_card_with_several_hypotheses_is_refused(model, tmp_path):
    _, _, out = model
    bad = tmp_path / "m"
    shutil.copytree(out, bad, ignore=shutil.ignore_patterns("checkpoints"))
    data = json.loads((bad / "card.json").read_text())
    data["action_modes"] = 3
    (bad / "card.json").write_text(json.dumps(data))
    with pytest.raises(CardError, match="3 hypotheses"):
        load_card(bad)
    data["action_modes"] = 1  # what older one-mode cards say
    (bad / "card.json").write_text(json.dumps(data))
    assert load_card(bad)["context_len"] == 4


def test_the_encoder_may_train_with_the_action_loss(model, capsys):
    """``dt_train.encoder_lr`` > 0: the encoder moves, the anchor keeps its latents near the frozen ones, the
    export's parity holds, and the onboard runtime plans with it."""
    from learning.export import load_torch_model
    from planner.dt.policy import DTPlanner
    from planner.observation import ObservationConfig, build_observation

    root, data, out = model
    cfg = root / "train_enc.yaml"
    cfg.write_text((root / "train.yaml").read_text().replace("val_every: 8}", "val_every: 8, encoder_lr: 0.001}"))
    tuned = root / "model_enc"
    assert main(["train", "--data", str(data), "--out", str(tuned), "--config", str(cfg), "--init-from", str(out),
                 "--no-progress"]) == 0
    src_enc, _ = load_torch_model(out)
    enc, _ = load_torch_model(tuned)
    moved = [not torch.equal(a, b) for a, b in zip(src_enc.state_dict().values(), enc.state_dict().values(),
                                                   strict=True)]
    assert all(moved)  # every layer of the encoder learned
    card = load_card(tuned)
    parity = card["parity"]["dataset"]
    assert parity["encoder_max_abs_err"] <= 1e-4 and parity["dt_max_abs_err"] <= 1e-4
    log = json.loads((tuned / "train_log.json").read_text())["dt"]
    assert all(0.0 <= h["val_anchor"] < 1.0 for h in log)  # the newest latent drifted, but not away
    obs_cfg = ObservationConfig()
    obs = build_observation(0.0, np.zeros(obs_cfg.shape, np.uint8), np.array([-3.9, -3.9, -1.9]),
                            np.array([1.0, 1.0, -1.5]), np.zeros(3), np.zeros(3), np.array([20.0, 1.0, -1.5]), obs_cfg)
    assert DTPlanner(tuned).plan(obs).trajectory is not None
    capsys.readouterr()
    assert main(["train", "--data", str(data), "--out", str(root / "model_enc_bad"), "--config", str(cfg),
                 "--no-progress"]) == 2
    assert "--init-from" in capsys.readouterr().err
