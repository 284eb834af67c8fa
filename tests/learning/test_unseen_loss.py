"""The clearance loss's unseen term (D75): collection records the columns the camera had observed, their distance
field is the gate's, and a plan into unobserved space costs while one within the known space does not."""

import numpy as np
import torch

from flightstack.cli import EXIT_USAGE, main
from learning.clearance_loss import Clearance, distance_fields, unseen_fields
from learning.collection import step_record
from learning.dataset import decode, encode
from planner.dt.normalization import Normalization, symmetries
from planner.localgrid import LocalGrid
from planner.observation import ObservationConfig, build_observation

NORM = Normalization(np.zeros(12), np.ones(12), 1.6, np.full(9, 2.0), 2.0, 100.0, 10.0)
SHAPE = (100, 100, 10)


def _obs(known):
    cfg = ObservationConfig()
    return build_observation(0.0, np.zeros(SHAPE, np.uint8), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
                             np.array([10.0, 0.0, 0.0]), cfg, 0.0, known)


class Seen:
    """What unseen_fields and the loss read of a StepData: maps (empty), the observed columns, targets."""

    def __init__(self, seen):
        self._seen = np.asarray(seen, bool)
        self.n_steps, self.obs_shape = len(seen), SHAPE
        self.seen_bits = np.packbits(self._seen.reshape(len(seen), -1), axis=1)
        self.target = np.zeros((len(seen), 12))
        self.traj_start = np.zeros(len(seen), int)

    def seen(self, idx):
        return self._seen[idx]

    def maps(self, idx):
        return np.zeros((len(idx), *SHAPE), np.float32)


def _known_up_to(i_max):
    """Every column up to ``i_max`` cells north (the vehicle's cell is 50) observed, none beyond."""
    seen = np.zeros((1, 100, 100), bool)
    seen[0, : i_max + 1] = True
    return seen


def test_collection_records_the_observed_columns_and_they_read_back():
    known = np.zeros(SHAPE, bool)
    known[40:70, 45:55, 4] = True  # one layer of a column is enough to have looked there
    rec = step_record({"obs_shape": list(SHAPE)}, [_obs(known), _obs(np.ones(SHAPE, bool))], np.zeros((2, 9)))
    back = decode(encode(rec))
    cols = np.unpackbits(back.seen_bits, axis=1, count=100 * 100).reshape(2, 100, 100).astype(bool)
    np.testing.assert_array_equal(cols[0], known.any(axis=2))
    assert cols[1].all()
    assert step_record({}, [_obs(None)], np.zeros((1, 9))).seen_bits is None  # the oracle: nothing unobserved


def test_the_unseen_field_is_the_gates():
    seen = _known_up_to(62)
    seen[0, 55:58, 40:44] = False  # a hole the camera has not looked into
    got = unseen_fields(Seen(seen), 0.1)[0] / 100.0
    known = np.repeat(seen[0][..., None], SHAPE[2], axis=2)
    gate = LocalGrid(np.zeros(SHAPE, np.uint8), np.zeros(3), 0.1, known).unseen_clearance
    near = gate < 2.5  # the field's cap
    np.testing.assert_allclose(got[near], gate[near], atol=0.006)
    assert (unseen_fields(Seen(np.ones((1, 100, 100), bool)), 0.1) == 255).all()


def test_a_plan_into_unobserved_space_costs_one_within_the_known_does_not_and_a_step_pulls_it_back():
    data = Seen(_known_up_to(60))  # known for 1 m ahead
    data.target[0, 3] = 0.6  # flying north at 0.6 m/s: 0.84 m by the gate's 1.4 s
    clear = Clearance(NORM, 0.1, 0.5, data, distance_fields(data, 0.1), symmetries(), unseen=unseen_fields(data, 0.1),
                      unseen_weight=1.0)
    ends, variant, mask = np.array([0]), np.array([0]), torch.ones(1, 1)
    out = torch.zeros(1, 1, 9, requires_grad=True)
    first = clear.loss(out, ends, variant, mask)  # no obstacle: only the unseen term, on its last early points
    assert first > 0.01
    first.backward()
    with torch.no_grad():
        assert clear.loss(out - 0.5 * out.grad / out.grad.norm(), ends, variant, mask) < first
    data.target[0, 3] = -0.6  # flying back into the known space
    assert clear.loss(torch.zeros(1, 1, 9), ends, variant, mask) == 0


def test_where_the_vehicle_is_already_near_unobserved_space_only_coming_nearer_costs():
    data = Seen(_known_up_to(51))  # unobserved 0.1 m ahead of the vehicle's cell: at rest, as after take-off
    clear = Clearance(NORM, 0.1, 0.5, data, distance_fields(data, 0.1), symmetries(), unseen=unseen_fields(data, 0.1),
                      unseen_weight=1.0)
    ends, variant, mask = np.array([0]), np.array([0]), torch.ones(1, 1)
    assert clear.loss(torch.zeros(1, 1, 9), ends, variant, mask) == 0  # hovering keeps its distance
    data.target[0, 4] = 0.3  # sideways along the edge of the known space
    assert clear.loss(torch.zeros(1, 1, 9), ends, variant, mask) < 1e-3
    data.target[0, 4], data.target[0, 3] = 0.0, 0.3  # into it
    assert clear.loss(torch.zeros(1, 1, 9), ends, variant, mask) > 0.05


def test_the_term_is_refused_on_data_without_observed_columns(model, tmp_path, capsys):
    root, data, out = model  # oracle data: every cell known, no seen_bits
    cfg = tmp_path / "train.yaml"
    cfg.write_text((root / "train.yaml").read_text().replace(
        "val_every: 8}", "val_every: 8, clearance_weight: 1.5, unseen_weight: 1.0}"))
    code = main(["train", "--data", str(data), "--out", str(tmp_path / "m"), "--config", str(cfg), "--init-from",
                 str(out), "--no-progress"])
    assert code == EXIT_USAGE and "seen_bits" in capsys.readouterr().err


def _write_dir(root, known):
    """A data directory of one expert flight of three steps, its observations' ``o_known`` ``known``."""
    from learning.dataset import TRAJ_DIR, build_manifest, write_bytes_atomic

    meta = {"suite": "grid", "world_seed": 1, "expert": "medial", "outcome": "goal", "obs_shape": list(SHAPE),
            "horizon_s": 2.0, "goal_ned_m": [10.0, 0.0, 0.0]}
    rec = step_record(meta, [_obs(known) for _ in range(3)], np.zeros((3, 9)))
    (root / TRAJ_DIR).mkdir(parents=True)
    write_bytes_atomic(root / TRAJ_DIR / "000000-grid-1-medial.npz", encode(rec))
    build_manifest(root, {})
    return root


def test_training_data_carries_the_observed_columns_and_counts_a_collection_without_them_all_observed(tmp_path):
    from learning.train_data import load_many

    known = np.zeros(SHAPE, bool)
    known[50:60, 50, 0] = True
    camera, oracle = _write_dir(tmp_path / "camera", known), _write_dir(tmp_path / "oracle", None)
    assert load_many([oracle], 2).seen_bits is None
    data = load_many([camera, oracle], 2)
    seen = data.seen(np.arange(data.n_steps))
    assert seen.shape == (6, 100, 100)
    np.testing.assert_array_equal(seen[:3], np.broadcast_to(known.any(axis=2), (3, 100, 100)))
    assert seen[3:].all()
