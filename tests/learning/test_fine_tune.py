"""`flightstack train --init-from`: a fine-tune starts from its source model (D33); a card with several
hypotheses, which D68 and D84–D86 rejected, is refused at load."""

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
