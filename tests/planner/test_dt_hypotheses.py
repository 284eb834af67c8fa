"""How the onboard planner flies a model with several hypotheses (D84, D86): in the model's own order, the first the
gate passes, as the model's own plan; the symmetric retries take each copy's first passing hypothesis."""

import numpy as np
import pytest

from flightstack.cli import main


@pytest.fixture(scope="module")
def several(model):
    root, data, _ = model
    cfg = root / "train_hypotheses.yaml"
    cfg.write_text((root / "train.yaml").read_text().replace("context_len: 4}", "context_len: 4, action_modes: 3}"))
    out = root / "model_hypotheses"
    assert main(["train", "--data", str(data), "--out", str(out), "--config", str(cfg), "--no-progress"]) == 0
    return out


class _Hypotheses:
    """An ONNX session stand-in with three hypotheses: 1 m ahead (north), 1 m east, 1 m west, scored ``logits``."""

    def __init__(self, norm, logits):
        from planner import quintic

        head = quintic.head_from_state(np.zeros(3), np.zeros(3), np.zeros(3))
        ends = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0))
        # network units as the runtime reads them back (unclipped: a tiny model's scale is narrow)
        self.actions = np.stack([quintic.solve_boundary(head, np.asarray(e), np.zeros(3), np.zeros(3), 2.0).reshape(-1)
                                 / norm.raw_per_net for e in ends])
        self.logits = np.asarray(logits, np.float32)

    def run(self, _names, feeds):
        k = feeds["mask"].shape[1]
        return [np.broadcast_to(self.actions, (1, k, 3, 9)).astype(np.float32),
                np.broadcast_to(self.logits, (1, k, 3)).astype(np.float32)]


def _walled():
    from planner.observation import ObservationConfig, build_observation

    cfg = ObservationConfig()
    o_map = np.zeros(cfg.shape, np.uint8)
    o_map[56:60, :, :] = 1  # a wall across the window 0.65 m north of the vehicle
    return build_observation(0.0, o_map, np.array([-3.9, -3.9, -1.9]), np.array([1.05, 1.05, -1.5]), np.zeros(3),
                             np.zeros(3), np.array([20.0, 1.0, -1.5]), cfg)


def _end(plan, obs):
    return plan.sample(np.array([obs.stamp_s + plan.duration_s]))[0] - obs.pos_ned_m


def test_a_model_with_several_hypotheses_plans_through_its_own_graph(several):
    from planner.dt.policy import DTPlanner
    from planner.observation import ObservationConfig, build_observation

    cfg = ObservationConfig()
    p = DTPlanner(several)
    obs = build_observation(0.0, np.zeros(cfg.shape, np.uint8), np.array([-3.9, -3.9, -1.9]),
                            np.array([1.0, 1.0, -1.5]), np.zeros(3), np.zeros(3), np.array([20.0, 1.0, -1.5]), cfg)
    result = p.plan(obs)
    assert result.trajectory is not None and result.own and result.hypothesis == 0  # no check: the first flies
    assert p._predict(p._context(0)).shape == (3, 9)  # every hypothesis is offered


@pytest.mark.parametrize("logits, flown, rank", [
    ((3.0, 2.0, 0.0), "east", 1),    # ahead is withheld (the wall): the next in the model's order passes, its own
    ((3.0, 0.0, 2.0), "west", 1),
    ((3.0, -9.0, 2.0), "west", 1),   # however unlikely the model finds a side, it is offered
    ((-1.0, -2.0, 3.0), "west", 0),  # the model's first choice passes
])
def test_the_models_first_hypothesis_that_passes_the_gate_flies(several, logits, flown, rank):
    from planner.dt.policy import DTPlanner
    from planner.dt.runtime import DTRuntimeConfig
    from safety.gate import Gate

    obs = _walled()
    off = DTRuntimeConfig(restart_withheld=False, symmetric_retries=False, guide_clearance_m=0.0)
    p = DTPlanner(several, cfg=off, check=Gate().check)
    p._dt = _Hypotheses(p.norm, logits)
    result = p.plan(obs)
    assert result.own and result.source == "plan" and result.reasons == () and result.hypothesis == rank
    np.testing.assert_allclose(_end(result.trajectory, obs)[:2], [0.0, 1.0 if flown == "east" else -1.0], atol=1e-6)


def test_where_every_hypothesis_is_withheld_the_models_first_is_named(several):
    from planner.dt.policy import DTPlanner
    from planner.dt.runtime import DTRuntimeConfig
    from safety.gate import Gate

    obs = _walled()
    off = DTRuntimeConfig(restart_withheld=False, symmetric_retries=False, guide_clearance_m=0.0)

    def only_north(traj, o):  # every plan that does not head north is withheld too
        return "unsafe" if _end(traj, o)[0] < 0.5 else Gate().check(traj, o)

    p = DTPlanner(several, cfg=off, check=only_north)
    p._dt = _Hypotheses(p.norm, (3.0, 2.0, 0.0))
    result = p.plan(obs)
    assert result.trajectory is None and result.reason == "unsafe" and result.hypothesis == 0
    np.testing.assert_allclose(_end(result.withheld, obs)[:2], [1.0, 0.0], atol=1e-6)  # the model's first choice


@pytest.fixture(scope="module")
def costed(model):
    root, data, _ = model
    cfg = root / "train_costed.yaml"
    cfg.write_text((root / "train.yaml").read_text().replace("context_len: 4}",
                                                             "context_len: 4, action_modes: 3, cost_head: true}"))
    out = root / "model_costed"
    assert main(["train", "--data", str(data), "--out", str(out), "--config", str(cfg), "--no-progress"]) == 0
    return out


def test_a_model_with_a_cost_per_hypothesis_declares_it_and_reports_what_it_chooses(costed):
    import json

    from planner.dt.card import load_card
    from planner.dt.policy import DTPlanner
    from planner.observation import ObservationConfig, build_observation

    card = load_card(costed)  # the graph's outputs are checked against the card's
    assert card["cost_head"] is True and card["action_modes"] == 3
    last = json.loads((costed / "train_log.json").read_text())["dt"][-1]
    for key in ("val_cost", "cost_flown_first", "cost_likeliest", "cost_cheapest"):
        assert 0.0 <= last[key] <= 1.0
    assert last["cost_cheapest"] <= min(last["cost_flown_first"], last["cost_likeliest"])
    cfg = ObservationConfig()
    obs = build_observation(0.0, np.zeros(cfg.shape, np.uint8), np.array([-3.9, -3.9, -1.9]),
                            np.array([1.0, 1.0, -1.5]), np.zeros(3), np.zeros(3), np.array([20.0, 1.0, -1.5]), cfg)
    result = DTPlanner(costed).plan(obs)
    assert result.trajectory is not None and result.own and result.hypothesis == 0


class _Costed(_Hypotheses):
    """The stand-in with a learned cost per hypothesis (ahead, east, west)."""

    def __init__(self, norm, logits, costs):
        super().__init__(norm, logits)
        self.costs = np.asarray(costs, np.float32)

    def run(self, _names, feeds):
        return [*super().run(_names, feeds), np.broadcast_to(self.costs, (1, feeds["mask"].shape[1], 3))]


@pytest.mark.parametrize("logits, costs, flown, rank", [
    ((3.0, 2.0, 0.0), (0.9, 0.1, 0.0), "east", 0),   # p (0.71, 0.26, 0.04) × (1 − c): east 0.24 first
    ((0.0, 0.0, 0.0), (0.1, 0.9, 0.5), "west", 1),   # ahead is likeliest and clearest but walled; then west
    ((3.0, 2.0, 0.0), (0.1, 0.9, 0.0), "west", 1),   # ahead withheld; west 0.04 before east 0.03
])
def test_likely_and_clear_hypotheses_fly_first(several, logits, costs, flown, rank):
    from planner.dt.policy import DTPlanner
    from planner.dt.runtime import DTRuntimeConfig
    from safety.gate import Gate

    obs = _walled()
    off = DTRuntimeConfig(restart_withheld=False, symmetric_retries=False, guide_clearance_m=0.0)
    p = DTPlanner(several, cfg=off, check=Gate().check)
    p._dt = _Costed(p.norm, logits, costs)
    result = p.plan(obs)
    assert result.own and result.source == "plan" and result.hypothesis == rank
    np.testing.assert_allclose(_end(result.trajectory, obs)[:2], [0.0, 1.0 if flown == "east" else -1.0], atol=1e-6)
