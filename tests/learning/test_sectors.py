"""Hypotheses by direction (D84): which sector a label heads into, the loss that trains each hypothesis on its
sector's labels, the fine-tune that starts them from a one-action model, and their export."""

import json
import math

import numpy as np
import pytest
import torch

from flightstack.cli import main
from learning.dt_objective import chosen_action, dt_loss
from learning.sectors import end_points, sector_of
from planner.dt.card import load_card


def _dirs(deg):
    a = np.radians(np.asarray(deg, float))
    return torch.tensor(np.stack([np.cos(a), np.sin(a)], -1)[None], dtype=torch.float32)  # (1, n, 2)


@pytest.mark.parametrize("way_deg", [0.0, 90.0, -135.0])
def test_a_label_falls_in_the_sector_of_its_direction_about_the_way_to_the_target(way_deg):
    rel = [0.0, 20.0, -20.0, 30.0, 44.0, -46.0, 80.0, -95.0, 170.0, -179.0]
    way = _dirs([way_deg] * len(rel))
    got = sector_of(_dirs(np.asarray(rel) + way_deg), way, 5, 45.0)[0].tolist()
    # the middle sector straight at the target; ±45° and ±90° about it; behind goes to the outer ones
    assert got == [2, 2, 2, 3, 3, 1, 4, 0, 4, 0]
    assert sector_of(_dirs(rel), _dirs([0.0] * len(rel)), 3, 45.0)[0].tolist() == [1, 1, 1, 2, 2, 0, 2, 0, 2, 0]


def test_a_plan_ends_where_its_quintic_goes():
    from planner import quintic
    from planner.dt.normalization import Normalization

    norm = Normalization(np.zeros(12), np.ones(12), 1.6, np.full(9, 20.0), 2.0, 100.0, 1.0)
    v0 = np.array([0.5, 0.2, 0.0])
    head = quintic.head_from_state(np.zeros(3), v0, np.zeros(3))
    tail = quintic.solve_boundary(head, np.array([1.2, -0.7, 0.0]), np.zeros(3), np.zeros(3), 2.0)
    act = torch.from_numpy(norm.action_in(tail.reshape(-1)))[None, None]
    target = torch.zeros(1, 1, 12)
    target[0, 0, 3:6] = torch.from_numpy(v0)
    np.testing.assert_allclose(end_points(act, target, norm)[0, 0].numpy(), [1.2, -0.7], atol=1e-4)


def test_each_label_trains_only_its_sectors_hypothesis_and_the_logits_toward_that_sector():
    act = torch.zeros(1, 1, 9)
    pred = torch.stack([torch.full((9,), 0.5), torch.full((9,), 0.1), torch.full((9,), 0.3)])[None, None]
    pred.requires_grad_(True)  # (1, 1, 3, 9)
    logits = torch.zeros(1, 1, 3, requires_grad=True)
    loss = dt_loss((pred, logits), act, torch.ones(1, 1), torch.tensor([[0]]), mode_weight=0.5)
    loss.backward()
    # sector 0's error, not the nearest hypothesis's
    assert float(loss.detach()) == pytest.approx(0.25 + 0.5 * math.log(3.0), rel=1e-6)
    g = pred.grad[0, 0, :, 0]
    assert float(g[0]) == pytest.approx(2 * 0.5 / 9, rel=1e-5) and float(g[1]) == 0.0 and float(g[2]) == 0.0
    assert float(logits.grad[0, 0, 0]) < 0 < float(logits.grad[0, 0, 1])  # the logits move toward sector 0
    with pytest.raises(ValueError, match="sector"):
        dt_loss((pred, logits), act, torch.ones(1, 1))
    one = torch.full((1, 1, 9), 0.2)  # one action: plain MSE
    assert float(dt_loss(one, act, torch.ones(1, 1))) == pytest.approx(0.04, rel=1e-6)


def test_the_first_action_flown_is_the_hypothesis_of_the_highest_logit():
    pred = torch.arange(2 * 3 * 9, dtype=torch.float32).reshape(1, 2, 3, 9)
    logits = torch.tensor([[[0.0, 2.0, 1.0], [3.0, 0.0, 1.0]]])
    chosen = chosen_action((pred, logits))
    assert torch.equal(chosen[0, 0], pred[0, 0, 1]) and torch.equal(chosen[0, 1], pred[0, 1, 0])


@pytest.mark.parametrize("modes", [1, 3])
def test_where_labels_go_either_way_one_action_learns_their_mean_and_sectors_learn_both(modes):
    from learning.dt_model import DecisionTransformer, DTConfig

    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=2, context_len=1, dropout=0.0,
                                         action_modes=modes), latent_dim=4)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    n = 64
    inputs = (torch.zeros(n, 1, 1), torch.zeros(n, 1, 4), torch.zeros(n, 1, 12), torch.zeros(n, 1, 9),
              torch.ones(n, 1))
    left = torch.arange(n) % 2 == 0  # the same state: half the labels go left round a pillar, half right
    side = torch.zeros(n, 1, 9)
    side[:, 0, 3] = torch.where(left, 0.6, -0.6)
    sector = torch.where(left, 2, 0)[:, None]  # as sector_of names them about a target straight ahead
    for _ in range(400):
        loss = dt_loss(model(*inputs), side, torch.ones(n, 1), sector if modes > 1 else None, mode_weight=0.1)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        out = model(*(x[:1] for x in inputs))
    if modes == 1:
        assert abs(float(out[0, 0, 3])) < 0.1  # the mean: neither side, into the pillar
    else:
        pred, logits = out
        assert float(pred[0, 0, 2, 3]) == pytest.approx(0.6, abs=0.1)  # the left sector goes left
        assert float(pred[0, 0, 0, 3]) == pytest.approx(-0.6, abs=0.1)  # the right one right
        p = torch.softmax(logits[0, 0], -1)
        assert abs(float(p[0]) - float(p[2])) < 0.15 and float(p[1]) < 0.1  # both sides about as likely


def test_a_fine_tune_with_sectors_starts_every_hypothesis_at_its_source_and_exports_them(model):
    import onnxruntime as ort

    from learning.export import load_torch_model

    root, data, out = model
    cfg = root / "train_sectors.yaml"
    # lr 0: the fine-tune is its starting point, so every hypothesis answers as its one-action source does
    cfg.write_text((root / "train.yaml").read_text()
                   .replace("context_len: 4}", "context_len: 4, action_modes: 3}")
                   .replace("val_every: 8}", "val_every: 8, lr: 0.0}"))
    ft = root / "model_sectors"
    assert main(["train", "--data", str(data), "--out", str(ft), "--config", str(cfg), "--init-from", str(out),
                 "--no-progress"]) == 0
    _, src_dt = load_torch_model(out)
    _, dt = load_torch_model(ft)
    rng = np.random.default_rng(1)
    k = 4
    x = (torch.from_numpy(rng.normal(size=(2, k, 1)).astype(np.float32)),
         torch.from_numpy(rng.normal(size=(2, k, 16)).astype(np.float32)),
         torch.from_numpy(rng.normal(size=(2, k, 12)).astype(np.float32)), torch.zeros(2, k, 9), torch.ones(2, k))
    with torch.no_grad():
        want = src_dt(*x)
        pred, logits = dt(*x)
    assert float((pred - want[:, :, None]).abs().max()) < 0.05 and float(logits.abs().max()) == 0.0
    card = load_card(ft)
    assert card["action_modes"] == 3
    assert all(card["parity"][kind]["dt_max_abs_err"] <= 1e-4 for kind in ("random", "dataset"))
    outputs = {o.name: o.shape for o in ort.InferenceSession(str(ft / "dt.onnx")).get_outputs()}
    assert outputs == {"action_pred": [1, 4, 3, 9], "mode_logits": [1, 4, 3]}
    last = json.loads((ft / "train_log.json").read_text())["dt"][-1]
    assert 0.0 <= last["val_sector_hit"] <= 1.0 and last["val_sector"] >= 0.0


def test_an_even_number_of_hypotheses_is_refused():
    from learning.dt_model import DecisionTransformer, DTConfig

    with pytest.raises(ValueError, match="odd"):
        DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=2, context_len=1, action_modes=4), latent_dim=4)
