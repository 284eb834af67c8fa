"""A several-mode action head (D32): its loss, its export and card, and how the onboard planner uses the modes."""

import json
import shutil

import numpy as np
import pytest
import torch

from flightstack.cli import main
from learning.dt_objective import chosen_action, dt_loss
from planner.dt.card import CardError, load_card


def test_winner_take_all_trains_the_nearest_mode_and_the_classifier_towards_it():
    act = torch.zeros(1, 1, 9)
    pred = torch.stack([torch.full((9,), 0.5), torch.full((9,), 0.1)])[None, None].requires_grad_(True)  # (1,1,2,9)
    logits = torch.zeros(1, 1, 2, requires_grad=True)
    loss = dt_loss((pred, logits), act, torch.ones(1, 1), wta_eps=0.1, mode_weight=0.5)
    loss.backward()
    mse = ((pred.detach() - act[:, :, None]) ** 2).mean(-1)[0, 0]  # 0.25, 0.01
    expected = 0.9 * mse[1] + 0.1 * mse.mean() + 0.5 * np.log(2.0)
    assert float(loss.detach()) == pytest.approx(float(expected), rel=1e-6)
    g = pred.grad[0, 0, :, 0]
    assert float(g[1]) == pytest.approx((0.9 + 0.05) * 2 * 0.1 / 9, rel=1e-5)  # the winner, mostly
    assert float(g[0]) == pytest.approx(0.05 * 2 * 0.5 / 9, rel=1e-5)  # the other, a little
    assert float(logits.grad[0, 0, 1]) < 0 < float(logits.grad[0, 0, 0])  # the classifier moves to the winner
    # A one-mode output is plain MSE, as before modes existed.
    one = torch.full((1, 1, 9), 0.2)
    assert float(dt_loss(one, act, torch.ones(1, 1), 0.1, 0.5)) == pytest.approx(0.04, rel=1e-6)


def test_the_first_action_flown_is_the_most_likely_mode():
    pred = torch.arange(2 * 3 * 9, dtype=torch.float32).reshape(1, 2, 3, 9)
    logits = torch.tensor([[[0.0, 2.0, 1.0], [3.0, 0.0, 1.0]]])
    chosen = chosen_action((pred, logits))
    assert torch.equal(chosen[0, 0], pred[0, 0, 1]) and torch.equal(chosen[0, 1], pred[0, 1, 0])


@pytest.fixture(scope="module")
def modal(model):
    root, data, _ = model
    cfg = root / "train_modes.yaml"
    cfg.write_text((root / "train.yaml").read_text().replace("context_len: 4}", "context_len: 4, action_modes: 3}"))
    out = root / "model_modes"
    assert main(["train", "--data", str(data), "--out", str(out), "--config", str(cfg), "--no-progress"]) == 0
    return out


def test_several_modes_export_with_parity_and_a_card_that_names_them(modal, tmp_path):
    import onnxruntime as ort

    card = load_card(modal)
    assert card["action_modes"] == 3
    for kind in ("random", "dataset"):
        assert card["parity"][kind]["dt_max_abs_err"] <= 1e-4  # actions and logits both
    outputs = {o.name: o.shape for o in ort.InferenceSession(str(modal / "dt.onnx")).get_outputs()}
    assert outputs == {"action_pred": [1, 4, 3, 9], "mode_logits": [1, 4, 3]}
    log = json.loads((modal / "train_log.json").read_text())["dt"][-1]
    assert 0.0 <= log["val_mode_hit"] <= 1.0 and log["val_nearest_mode"] <= log["val"] + 1e-9
    bad = tmp_path / "m"
    shutil.copytree(modal, bad, ignore=shutil.ignore_patterns("checkpoints"))
    data = json.loads((bad / "card.json").read_text())
    data["action_modes"] = 1  # a card that does not say what the graph gives
    (bad / "card.json").write_text(json.dumps(data))
    with pytest.raises(CardError, match="declares outputs"):
        load_card(bad)


class _Hypotheses:
    """An ONNX session stand-in with three hypotheses: 1 m ahead (+x), 1 m to the east (+y), 1 m to the west,
    with the model's scores ``logits``."""

    def __init__(self, norm, logits):
        from planner import quintic

        head = quintic.head_from_state(np.zeros(3), np.zeros(3), np.zeros(3))
        ends = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0))
        self.actions = np.stack([norm.action_in(quintic.solve_boundary(head, np.asarray(e), np.zeros(3), np.zeros(3),
                                                                       2.0).reshape(-1)) for e in ends])
        self.logits = np.asarray(logits, np.float32)

    def run(self, _names, feeds):
        k = feeds["mask"].shape[1]
        return [np.broadcast_to(self.actions, (1, k, 3, 9)).astype(np.float32),
                np.broadcast_to(self.logits, (1, k, 3)).astype(np.float32)]


def test_a_several_mode_model_plans_through_its_own_graph(modal):
    from planner.dt.policy import DTPlanner
    from planner.observation import ObservationConfig, build_observation

    cfg = ObservationConfig()
    p = DTPlanner(modal)
    obs = build_observation(0.0, np.zeros(cfg.shape, np.uint8), np.array([-3.9, -3.9, -1.9]),
                            np.array([1.0, 1.0, -1.5]), np.zeros(3), np.zeros(3), np.array([20.0, 1.0, -1.5]), cfg)
    result = p.plan(obs)
    assert result.trajectory is not None and result.own and p.last_mode == 0  # no check: the most likely flies
    assert len(p._predict(p._context(0))) in (1, 2, 3)  # the hypotheses the model gives 5 % or more


@pytest.mark.parametrize("logits, flown", [
    ((3.0, 2.0, 0.0), "east"),    # ahead is withheld (the wall): the next most likely passes, as its own plan
    ((3.0, 0.0, 2.0), "west"),
    ((3.0, -2.0, 2.0), "west"),   # east (p < 0.05) is never flown
    ((3.0, -2.0, -2.0), None),    # nothing likely enough passes: withheld, the most likely plan named
])
def test_the_most_likely_hypothesis_that_passes_the_gate_flies(modal, logits, flown):
    from planner.dt.policy import DTPlanner
    from planner.dt.runtime import DTRuntimeConfig
    from planner.observation import ObservationConfig, build_observation
    from safety.gate import Gate

    cfg = ObservationConfig()
    o_map = np.zeros(cfg.shape, np.uint8)
    o_map[56:60, :, :] = 1  # a wall across the window 0.65 m north of the vehicle
    here = np.array([1.05, 1.05, -1.5])
    obs = build_observation(0.0, o_map, np.array([-3.9, -3.9, -1.9]), here, np.zeros(3), np.zeros(3),
                            np.array([20.0, 1.0, -1.5]), cfg)

    def _end(plan, obs):
        return plan.sample(np.array([obs.stamp_s + plan.duration_s]))[0] - obs.pos_ned_m

    off = DTRuntimeConfig(restart_withheld=False, symmetric_retries=False, repair_iters=0, guide_clearance_m=0.0)
    p = DTPlanner(modal, cfg=off, check=Gate().check)
    p._dt = _Hypotheses(p.norm, logits)
    result = p.plan(obs)
    if flown is None:
        assert result.trajectory is None and result.reason == "unsafe"
        np.testing.assert_allclose(_end(result.withheld, obs)[:2], [1.0, 0.0], atol=1e-6)  # the most likely
        return
    assert result.own and result.source == "plan" and result.reasons == ()
    np.testing.assert_allclose(_end(result.trajectory, obs)[:2], [0.0, 1.0 if flown == "east" else -1.0], atol=1e-6)
    assert p.last_mode == 1


@pytest.mark.parametrize("modes", [1, 2])
def test_where_experts_go_either_way_one_mode_learns_their_mean_and_two_learn_both(modes):
    from learning.dt_model import DecisionTransformer, DTConfig

    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=2, context_len=1, dropout=0.0,
                                         action_modes=modes), latent_dim=4)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    n = 64
    inputs = (torch.zeros(n, 1, 1), torch.zeros(n, 1, 4), torch.zeros(n, 1, 12), torch.zeros(n, 1, 9),
              torch.ones(n, 1))
    side = torch.zeros(n, 1, 9)
    side[:, 0, 3] = torch.where(torch.arange(n) % 2 == 0, 0.6, -0.6)  # the same state: half go left, half right
    for _ in range(400):
        loss = dt_loss(model(*inputs), side, torch.ones(n, 1), wta_eps=0.05, mode_weight=0.1)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        out = model(*(x[:1] for x in inputs))
    if modes == 1:
        assert abs(float(out[0, 0, 3])) < 0.1  # the mean: neither side, a stall
    else:
        pred, logits = out
        np.testing.assert_allclose(sorted(pred[0, 0, :, 3].tolist()), [-0.6, 0.6], atol=0.1)  # both sides
        assert abs(float(torch.softmax(logits[0, 0], -1)[0]) - 0.5) < 0.15  # about as likely


def test_fine_tuning_starts_from_the_source_model_in_every_mode(model, capsys):
    from learning.export import load_torch_model

    root, data, out = model
    cfg = root / "train_ft.yaml"
    # lr 0: the fine-tune is its starting point, so it must answer as its source does, in all 3 modes
    cfg.write_text((root / "train.yaml").read_text()
                   .replace("context_len: 4}", "context_len: 4, action_modes: 3}")
                   .replace("val_every: 8}", "val_every: 8, lr: 0.0}"))
    ft = root / "model_ft"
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
        want = src_dt(*x)
        pred, logits = dt(*x)
    assert float((pred - want[:, :, None]).abs().max()) < 0.05  # every mode near the source's one answer
    assert float(logits.abs().max()) == 0.0
    bad = root / "train_bad.yaml"
    bad.write_text((root / "train.yaml").read_text().replace("latent_dim: 16", "latent_dim: 32"))
    capsys.readouterr()
    assert main(["train", "--data", str(data), "--out", str(root / "model_bad"), "--config", str(bad),
                 "--init-from", str(out), "--no-progress"]) == 2
    assert "autoencoder config" in capsys.readouterr().err
