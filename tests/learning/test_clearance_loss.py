"""The clearance loss (D72): plans are rolled out as the runtime's quintic, looked up in the step's distance
field, and a plan through an obstacle costs until a gradient step moves it off; training reports it."""

import json

import numpy as np
import torch

from flightstack.cli import main
from learning.clearance_loss import Clearance, distance_fields, window_fields
from planner import quintic
from planner.dt.normalization import Normalization, symmetries, transform_maps

NORM = Normalization(np.zeros(12), np.ones(12), 1.6, np.full(9, 2.0), 2.0, 100.0, 10.0)


class Maps:
    """What distance_fields reads of a StepData: its maps."""

    def __init__(self, maps):
        self._maps = maps
        self.n_steps, self.obs_shape = len(maps), maps.shape[1:]

    def maps(self, idx):
        return self._maps[idx].astype(np.float32)


def _pillar_maps(cells):
    maps = np.zeros((len(cells), 100, 100, 10), bool)
    for n, (i, j) in enumerate(cells):
        maps[n, i, j, 3:7] = True
    return maps


def test_the_plan_points_are_the_runtimes_quintic():
    clear = Clearance(NORM, 0.1, 0.35, None, None, None)
    rng = np.random.default_rng(0)
    tail = rng.normal(size=(3, 3)) * 0.05
    vel, acc = np.array([0.5, -0.2, 0.0]), np.array([0.1, 0.3, 0.0])
    ref = quintic.evaluate(quintic.from_head_tail(quintic.head_from_state(np.zeros(3), vel, acc), tail),
                           clear.t.numpy())[:, :2]
    net = torch.from_numpy(NORM.action_in(tail.reshape(9)))[None, None]
    pts = clear.points(net, torch.tensor(vel[:2]).float()[None, None], torch.tensor(acc[:2]).float()[None, None])
    np.testing.assert_allclose(pts[0, 0].numpy(), ref, atol=1e-5)


def test_the_field_is_the_distance_to_the_nearest_occupied_cell_less_half_a_cell():
    fields = distance_fields(Maps(_pillar_maps([(60, 50)])), 0.1)
    assert fields.dtype == np.uint8 and fields.shape == (1, 100, 100)
    assert fields[0, 50, 50] == 95  # 1.0 m between the cell centres, 0.05 m of it inside the occupied cell
    assert fields[0, 60, 50] == 0
    empty = distance_fields(Maps(np.zeros((1, 100, 100, 10), bool)), 0.1)
    assert (empty == 255).all()  # nothing within reach: the cap, not a distance to nowhere


def test_a_window_seen_under_a_symmetry_has_the_field_of_its_turned_map():
    maps = _pillar_maps([(60, 47)])
    fields = distance_fields(Maps(maps), 0.1)
    mats = symmetries()
    for u in range(8):
        turned = distance_fields(Maps(transform_maps(maps, mats[u])), 0.1)
        got = window_fields(fields, np.array([[0]]), np.array([u]), mats)[0, 0].numpy()
        np.testing.assert_allclose(got, turned[0] / 100.0)


def test_a_plan_through_a_pillar_costs_and_a_gradient_step_moves_it_off():
    maps = _pillar_maps([(58, 51)])  # a pillar 0.8 m ahead, a cell to the side
    data = Maps(maps)
    data.target = np.zeros((1, 12))
    data.target[0, 3] = 0.6  # flying at 0.6 m/s straight at it
    data.traj_start = np.zeros(1, int)
    clear = Clearance(NORM, 0.1, 0.35, data, distance_fields(data, 0.1), symmetries())
    out = torch.zeros(1, 1, 9, requires_grad=True)
    ends, variant, mask = np.array([0]), np.array([0]), torch.ones(1, 1)
    first = clear.loss(out, ends, variant, mask)
    assert first > 0.1
    first.backward()
    with torch.no_grad():
        moved = out - 0.5 * out.grad / out.grad.norm()
    assert clear.loss(moved, ends, variant, mask) < first
    d_before = clear.distances(out.detach(), ends, variant).min()
    assert clear.distances(moved, ends, variant).min() > d_before
    assert out.grad[0, 0, 3:6].abs().sum() > 0  # the sideways (y) coefficients are what moves
    data.target[0, 3] = -0.6  # flying away from it: nothing to pay
    assert clear.loss(torch.zeros(1, 1, 9), ends, variant, mask) == 0


def test_a_fine_tune_with_the_loss_reports_it(model, tmp_path):
    root, data, out = model
    cfg = tmp_path / "train.yaml"
    cfg.write_text((root / "train.yaml").read_text().replace("val_every: 8}", "val_every: 8, clearance_weight: 1.5}"))
    ft = tmp_path / "m"
    assert main(["train", "--data", str(data), "--out", str(ft), "--config", str(cfg), "--init-from", str(out),
                 "--no-progress"]) == 0
    last = json.loads((ft / "train_log.json").read_text())["dt"][-1]
    for key in ("val_clearance", "val_too_near", "label_too_near"):
        assert 0.0 <= last[key] <= 1.0
