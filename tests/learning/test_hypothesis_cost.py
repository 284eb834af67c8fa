"""The learned cost per hypothesis (D68): its target, read off the step's map; its export; the runtime's order."""

import json

import numpy as np
import pytest
import torch

from flightstack.cli import main
from learning.hypothesis_cost import (
    CostConfig,
    batch_costs,
    clearance_fields,
    hypothesis_positions,
    hypothesis_top_speed,
    plan_costs,
)
from planner import quintic
from planner.dt.card import load_card
from planner.dt.normalization import Normalization, symmetries, transform_actions

SHAPE = (100, 100, 10)
RES = 0.1


def _wall_map(first_row: int) -> np.ndarray:
    o = np.zeros(SHAPE, np.uint8)
    o[first_row:first_row + 3, :, 4] = 1  # a wall across the window (one layer only: any height counts)
    return o


def _fields(*maps: np.ndarray) -> np.ndarray:
    bits = np.packbits(np.stack(maps).reshape(len(maps), -1), axis=1)
    return clearance_fields(bits, SHAPE, RES)


def _tail(end_xy, vel=(0.0, 0.0)) -> np.ndarray:
    """a3..a5 (9,) of a rest-to-rest 2 s quintic from the window centre to ``end_xy``."""
    head = quintic.head_from_state(np.zeros(3), np.array([*vel, 0.0]), np.zeros(3))
    return quintic.solve_boundary(head, np.array([*end_xy, 0.0]), np.zeros(3), np.zeros(3), 2.0).reshape(-1)


def test_the_field_is_the_gates_clearance():
    field = _fields(_wall_map(60), np.zeros(SHAPE, np.uint8))
    # Row 60's nearest cell centre is 1.0 m north of cell 50's; the gate's clearance takes half a cell diagonal
    # off it (0.929 m), in float16's precision; an empty window reads far.
    assert float(field[0, 50, 50]) == pytest.approx(1.0 - 0.1 * np.sqrt(0.5), abs=2e-3)
    assert float(field[0, 61, 10]) == 0.0 and float(field[0, 40, 90]) == pytest.approx(2.0 - 0.0707, abs=4e-3)
    assert float(field[1].min()) >= 10.0


def test_a_plan_into_the_wall_costs_and_one_along_it_or_away_does_not():
    field = _fields(_wall_map(60))[0]
    plans = np.stack([_tail((1.0, 0.0)), _tail((0.0, 1.5)), _tail((-1.0, 0.0)), _tail((0.5, 0.0))])
    offsets = hypothesis_positions(plans, np.zeros((4, 3)), np.zeros((4, 3)), 2.0, 10)
    np.testing.assert_allclose(offsets[0, -1], [1.0, 0.0], atol=1e-9)  # the quintic's end, horizontally
    cost = plan_costs(offsets[None], field[None], RES, 0.9)[0]
    assert cost[0] == 1.0  # ends at the wall (its clearance there 0)
    assert cost[1] == 0.0  # along it, 0.93 m off: more than 0.9, free
    assert cost[2] == 0.0  # away
    assert cost[3] == pytest.approx(1 - (0.5 - 0.0707) / 0.9, abs=0.02)  # stops 0.43 m short: about half
    # The start's velocity counts: the same tail flown at 1 m/s north runs 2 m further, into the wall.
    fast = hypothesis_positions(plans[2:3], np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 3)), 2.0, 10)
    assert plan_costs(fast[None], field[None], RES, 0.9)[0, 0] > 0.0


def test_a_hypothesis_costs_the_same_under_every_symmetry_it_was_shown():
    """Training draws windows under the 8 plane symmetries; each hypothesis is turned back into its data's frame
    before its cost is read, so a turned window's turned answer costs what the original's did."""
    field = _fields(_wall_map(60))
    norm = Normalization(np.zeros(12), np.ones(12), 1.6, np.full(9, 20.0), 2.0, 100.0, 1.0)  # nothing clips
    raw = np.stack([_tail((1.0, 0.0)), _tail((0.3, 1.2)), _tail((-0.5, -0.5))])  # (M, 9) in the data's frame
    target = np.zeros((1, 1, 12))
    target[0, 0, 3:6] = (0.4, 0.1, 0.0)
    mats = symmetries()
    want = None
    for m in mats:
        seen = transform_actions(raw, np.repeat(m[None], 3, 0))  # as the network would answer the turned window
        pred = norm.action_in(seen)[None, None]  # (1, 1, M, 9)
        got = batch_costs(pred, target, field[None], m[None], norm, RES, CostConfig())
        want = got if want is None else want
        np.testing.assert_allclose(got, want, atol=1e-6)
    assert want[0, 0, 0] == 1.0 and want[0, 0, 2] < 0.5  # into the wall; back and away (0.8 m drift north)


def test_a_hypothesis_the_gate_would_withhold_as_too_fast_costs_as_much_as_a_collision():
    field = _fields(np.zeros(SHAPE, np.uint8))  # nothing to hit
    norm = Normalization(np.zeros(12), np.ones(12), 1.6, np.full(9, 20.0), 2.0, 100.0, 1.0)
    raw = np.stack([_tail((1.0, 0.0)), _tail((3.0, 0.0))])  # rest to rest over 2 s: peak 0.94 and 2.8 m/s
    np.testing.assert_allclose(hypothesis_top_speed(raw, np.zeros(3), np.zeros(3), 2.0, 201),
                               [15 / 16, 45 / 16], rtol=1e-3)  # a quintic's peak: 15/8 of the mean speed
    pred = norm.action_in(raw)[None, None]
    got = batch_costs(pred, np.zeros((1, 1, 12)), field[None], np.eye(2)[None], norm, RES, CostConfig())
    np.testing.assert_allclose(got[0, 0], [0.0, 1.0])


@pytest.fixture(scope="module")
def costed(model):
    root, data, _ = model
    cfg = root / "train_cost.yaml"
    cfg.write_text((root / "train.yaml").read_text()
                   .replace("context_len: 4}", "context_len: 4, action_modes: 3, cost_head: true}"))
    out = root / "model_cost"
    assert main(["train", "--data", str(data), "--out", str(out), "--config", str(cfg), "--no-progress"]) == 0
    return out


def test_the_cost_head_exports_with_parity_and_a_card_that_names_it(costed):
    import onnxruntime as ort

    card = load_card(costed)
    assert card["hypothesis_cost"] is True and card["action_modes"] == 3
    for kind in ("random", "dataset"):
        assert card["parity"][kind]["dt_max_abs_err"] <= 1e-4  # actions, logits and costs
    outputs = {o.name: o.shape for o in ort.InferenceSession(str(costed / "dt.onnx")).get_outputs()}
    assert outputs == {"action_pred": [1, 4, 3, 9], "mode_logits": [1, 4, 3], "hypothesis_cost": [1, 4, 3]}
    log = json.loads((costed / "train_log.json").read_text())["dt"][-1]
    assert 0.0 <= log["val_cost_best"] <= log["val_cost_of_cheapest"] <= 1.0 and log["val_cost_mse"] >= 0.0


def test_the_cost_head_learns_what_its_hypotheses_cost():
    """A DT shown two kinds of state (latent ±1) whose three hypotheses cost (0.9, 0.1, 0.5) and (0.2, 0.8, 0.0)
    learns to rank them, the action loss beside it."""
    from learning.dt_model import DecisionTransformer, DTConfig
    from learning.dt_objective import chosen_action, cost_loss, dt_loss

    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=2, context_len=1, dropout=0.0,
                                         action_modes=3, cost_head=True), latent_dim=4)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    n = 32
    lat = torch.zeros(n, 1, 4)
    lat[:, 0, 0] = torch.where(torch.arange(n) % 2 == 0, 1.0, -1.0)
    inputs = (torch.zeros(n, 1, 1), lat, torch.zeros(n, 1, 12), torch.zeros(n, 1, 9), torch.ones(n, 1))
    target = torch.where(lat[:, :, :1] > 0, torch.tensor([0.9, 0.1, 0.5]), torch.tensor([0.2, 0.8, 0.0]))
    for _ in range(300):
        out = model(*inputs)
        loss = dt_loss(out, torch.zeros(n, 1, 9), torch.ones(n, 1), 0.05, 0.01) + cost_loss(out[2], target,
                                                                                            torch.ones(n, 1))
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        out = model(*(x[:2] for x in inputs))
    np.testing.assert_allclose(out[2][:, 0].numpy(), target[:2, 0].numpy(), atol=0.1)
    chosen = chosen_action(out)  # the cheapest is tried first
    assert torch.equal(chosen[0, 0], out[0][0, 0, 1]) and torch.equal(chosen[1, 0], out[0][1, 0, 2])


class _Costed:
    """An ONNX session stand-in: three hypotheses (1 m ahead, east, west) with the model's scores and costs."""

    def __init__(self, norm, logits, costs):
        ends = ((1.0, 0.0), (0.0, 1.0), (0.0, -1.0))
        self.actions = np.stack([norm.action_in(_tail(e)) for e in ends])
        self.logits, self.costs = np.asarray(logits, np.float32), np.asarray(costs, np.float32)

    def run(self, _names, feeds):
        k = feeds["mask"].shape[1]
        return [np.broadcast_to(self.actions, (1, k, 3, 9)).astype(np.float32),
                np.broadcast_to(self.logits, (1, k, 3)).astype(np.float32),
                np.broadcast_to(self.costs, (1, k, 3)).astype(np.float32)]


@pytest.mark.parametrize("logits, costs, flown", [
    ((1.0, 0.5, 0.0), (0.1, 0.5, 0.0), "west"),   # the cheapest flies, not the most likely
    ((3.0, 2.0, 0.0), (0.0, 0.5, 0.9), "ahead"),
    ((3.0, 2.0, -2.0), (0.3, 0.5, 0.0), "ahead"),  # west (p < 0.05) is never flown, however cheap
])
def test_a_model_with_a_cost_head_flies_its_cheapest_hypothesis(costed, logits, costs, flown):
    from planner.dt.policy import DTPlanner
    from planner.dt.runtime import DTRuntimeConfig
    from planner.observation import ObservationConfig, build_observation

    cfg = ObservationConfig()
    obs = build_observation(0.0, np.zeros(cfg.shape, np.uint8), np.array([-3.9, -3.9, -1.9]),
                            np.array([1.05, 1.05, -1.5]), np.zeros(3), np.zeros(3), np.array([20.0, 1.0, -1.5]), cfg)
    off = DTRuntimeConfig(restart_withheld=False, symmetric_retries=False, repair_iters=0, guide_clearance_m=0.0)
    p = DTPlanner(costed, cfg=off)
    p._dt = _Costed(p.norm, logits, costs)
    result = p.plan(obs)
    end = result.trajectory.sample(np.array([result.trajectory.duration_s]))[0] - obs.pos_ned_m
    want = {"ahead": (1.0, 0.0), "west": (0.0, -1.0)}[flown]
    assert result.own and p.last_mode == 0
    np.testing.assert_allclose(end[:2], want, atol=1e-6)


def test_a_fine_tune_keeps_its_sources_cost_head_and_a_new_one_starts_its_own():
    from learning.dt_model import DecisionTransformer, DTConfig
    from learning.dt_objective import init_dt_from

    def dt(modes, cost, seed):
        torch.manual_seed(seed)
        return DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=2, context_len=2, action_modes=modes,
                                            cost_head=cost), latent_dim=4)

    src, same, fresh = dt(3, True, 0), dt(3, True, 1), dt(3, True, 2)
    before = fresh.cost_head.weight.clone()
    init_dt_from(same, src, seed=0)
    init_dt_from(fresh, dt(1, False, 3), seed=0)  # from a one-mode model: the cost head is the new model's own
    assert torch.equal(same.cost_head.weight, src.cost_head.weight)
    assert torch.equal(fresh.cost_head.weight, before)
    with pytest.raises(ValueError, match="action_modes"):
        dt(1, True, 0)
